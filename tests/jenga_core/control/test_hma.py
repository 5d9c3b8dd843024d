from __future__ import annotations

import numpy as np
import pytest

from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAConfig, HMAController
from jenga_core.control.mpc import MPCConfig
from jenga_core.game.play import PlayConfig, play_game, table1_counts
from jenga_core.inference.belief import Belief, PushBuffer
from tests.jenga_core.control.test_toys import F, ToyInference, ToyModel, contact_state, run_toy_push

GAP = 4
"""Steps out of contact at the start of a toy push (the primitive's 4 mm standoff)."""


def _controller(seed: int = 0, noisy: bool = True) -> HMAController:
    model = ToyModel()
    return HMAController(
        model,
        ToyInference(model),
        HMAConfig(mpc=MPCConfig(samples=64, seed=seed)),
        noise_rng=np.random.default_rng(seed + 100) if noisy else None,
    )


def test_hma_retracts_from_a_stuck_block_within_a_few_steps_of_contact() -> None:
    hma = _controller()
    _, actions, retracted = run_toy_push(
        hma, contact_state(gap_steps=GAP), Concept.NO_MOVE, 30, np.random.default_rng(1), contact_after=GAP
    )
    assert retracted
    assert len(actions) <= GAP + 4, f"retracted after {len(actions)} steps"
    trace = hma.belief_trace()
    assert trace.shape == (len(actions) + 1, 4)
    assert trace[GAP, Concept.NO_BLOCK] > 0.8, "out of contact it believes in no block"
    assert trace[-1, Concept.NO_MOVE] > hma.config.retract_threshold
    np.testing.assert_allclose(trace.sum(axis=1), 1.0)


def test_hma_pushes_an_easy_block_out_without_retracting() -> None:
    hma = _controller()
    first = contact_state(gap_steps=GAP, theta=0.03)
    states, _, retracted = run_toy_push(hma, first, Concept.EASY_MOVE, 30, np.random.default_rng(2), contact_after=GAP)
    assert not retracted
    assert states[-1, F["q_x"]] - first[F["q_x"]] > 0.022, "the block came out"
    assert hma.belief_trace()[-1, Concept.EASY_MOVE] > 0.8
    assert abs(states[-1, F["q_theta"]]) < 0.03, "and it was kept from turning further"


def test_hma_is_deterministic_and_sees_noisy_states_only_when_asked() -> None:
    runs = []
    for _ in range(2):
        hma = _controller(seed=4)
        _, actions, _ = run_toy_push(
            hma, contact_state(gap_steps=GAP), Concept.EASY_MOVE, 8, np.random.default_rng(3), contact_after=GAP
        )
        runs.append(actions)
    np.testing.assert_array_equal(runs[0], runs[1])
    s = contact_state()
    assert np.array_equal(_controller(noisy=False).observe(s), s)
    assert not np.array_equal(_controller(noisy=True).observe(s), s)


def test_hma_needs_a_concept_model() -> None:
    class NoConcepts(ToyModel):
        uses_concepts = False

    with pytest.raises(ValueError, match="uses concepts"):
        HMAController(NoConcepts(), ToyInference(ToyModel()))


def test_hma_plays_a_short_game_on_a_simulated_tower() -> None:
    hma = _controller(noisy=False)
    game = play_game(0, hma, PlayConfig(max_pushes=3))
    assert len(game.pushes) == 3
    for push, trace in zip(game.pushes, game.belief_traces, strict=True):
        assert trace is not None and trace.shape[1] == 4
        assert trace.shape[0] == len(push.samples) + 1, "the prior, then one belief after every sample"
    assert 0 <= game.score <= game.placed <= len(game.extractions) <= len(game.pushes)
    counts = table1_counts([game]).all
    assert counts.push_successes == len(game.extractions) and counts.place_successes == game.placed


class SureItIsStuck(ToyInference):
    """An inference that believes "no move" from the first step, touched or not (an undertrained
    model during the approach)."""

    def posterior(self, buffer: PushBuffer) -> Belief:
        belief = super().posterior(buffer)
        return Belief(np.array([0.004, 0.99, 0.003, 0.003]), belief.state_mean, belief.state_std)


def test_hma_decides_retraction_in_contact_only() -> None:
    model = ToyModel()
    hma = HMAController(model, SureItIsStuck(model), HMAConfig(mpc=MPCConfig(samples=16)))
    _, actions, retracted = run_toy_push(
        hma, contact_state(gap_steps=GAP), Concept.EASY_MOVE, 30, np.random.default_rng(1), contact_after=GAP
    )
    assert retracted
    # travel reaches the standoff plus a step at step 5: three sure beliefs in contact, then back
    contact_step = round(hma.config.contact_travel / 0.001)
    assert len(actions) == contact_step + hma.config.retract_consecutive - 1
    untouched = hma.config.min_steps + hma.config.retract_consecutive - 1
    assert len(actions) > untouched, "counting beliefs before contact, it would have left at step 5"


@pytest.mark.parametrize("concept", [Concept.NO_MOVE, Concept.EASY_MOVE])
def test_the_mpc_retracts_from_a_stuck_block_and_pushes_an_easy_one(concept: Concept) -> None:
    model = ToyModel()
    hma = HMAController(model, ToyInference(model), HMAConfig(mpc=MPCConfig(samples=64), retraction="mpc"))
    _, actions, retracted = run_toy_push(
        hma, contact_state(gap_steps=GAP), concept, 30, np.random.default_rng(5), contact_after=GAP
    )
    assert retracted == (concept == Concept.NO_MOVE)
    if retracted:
        assert GAP < len(actions) <= GAP + 6, f"retracted after {len(actions)} steps"


def test_hma_config_refuses_nonsense() -> None:
    with pytest.raises(ValueError, match="retraction"):
        HMAConfig(retraction="never")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="p_weight"):
        HMAConfig(p_weight=-1.0)
