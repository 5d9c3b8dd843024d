from __future__ import annotations

import numpy as np
import pytest

from jenga_core.concepts.concept import Concept
from jenga_core.control.mpc import MPCConfig, MPCPolicy, plan, rollout_concepts, rollout_fixed, sample_sequences
from jenga_core.models.protocol import StatePrediction
from jenga_core.primitives.push import ConstantPush
from tests.jenga_core.control.test_toys import F, ToyModel, contact_state, run_toy_push

R_G = 0.023


def _misalignment(states: np.ndarray) -> float:
    """Mean over the last 10 steps of |q_y| + r_g |theta| (metres)."""
    tail = states[-10:]
    return float(np.mean(np.abs(tail[:, F["q_y"]]) + R_G * np.abs(tail[:, F["q_theta"]])))


def test_sequences_respect_the_limits_and_hold_the_previous_action() -> None:
    config = MPCConfig(samples=64)
    seqs = sample_sequences(np.array([0.1, 0.002]), config, np.random.default_rng(0))
    assert seqs.shape == (64, config.horizon, 2)
    assert np.all(np.abs(seqs[..., 0]) <= config.max_heading)
    assert np.all(np.abs(seqs[..., 1]) <= config.max_contact)
    np.testing.assert_allclose(seqs[0], np.tile([0.1, 0.002], (config.horizon, 1)))
    assert seqs[..., 1].std() > 0.002, "contact locations are spread over the face"


def test_mpc_straightens_a_turning_block_better_than_pushing_straight() -> None:
    first = contact_state(theta=0.06, q_y=0.001)
    steps = 30
    straight, _, _ = run_toy_push(ConstantPush(), first, Concept.EASY_MOVE, steps, np.random.default_rng(1))
    policy = MPCPolicy(ToyModel(), MPCConfig(seed=3), concept=Concept.EASY_MOVE)
    mpc, actions, retracted = run_toy_push(policy, first, Concept.EASY_MOVE, steps, np.random.default_rng(1))
    assert not retracted
    assert _misalignment(mpc) < 0.3 * _misalignment(straight), (_misalignment(mpc), _misalignment(straight))
    progress = mpc[-1, F["q_x"]] - first[F["q_x"]]
    assert progress > 0.8 * (straight[-1, F["q_x"]] - first[F["q_x"]]), "it still drives the block out"
    assert np.abs(actions[:, 1]).max() > 0.001, "it corrects by moving the contact location"


def test_mpc_is_deterministic_for_a_seed() -> None:
    state = contact_state(theta=0.03)
    a = plan(ToyModel(), state, np.zeros(2), MPCConfig(seed=5), np.random.default_rng(5), concept=Concept.EASY_MOVE)
    b = plan(ToyModel(), state, np.zeros(2), MPCConfig(seed=5), np.random.default_rng(5), concept=Concept.EASY_MOVE)
    np.testing.assert_array_equal(a.action, b.action)
    np.testing.assert_array_equal(a.costs, b.costs)
    assert a.cost == a.costs.min()


def test_concept_rollouts_are_each_concepts_rollout_and_a_sure_belief_stays() -> None:
    model = ToyModel()
    config = MPCConfig(samples=16)
    seqs = sample_sequences(np.zeros(2), config, np.random.default_rng(0))
    state = contact_state(theta=0.02)
    probs = np.zeros(4)
    probs[Concept.EASY_MOVE] = 1.0
    codes, weights, by_concept, no_move = rollout_concepts(model, state, seqs, probs, observation_var=1e-8)
    np.testing.assert_array_equal(codes, np.arange(4))
    for c in Concept:
        np.testing.assert_allclose(by_concept[c], rollout_fixed(model, state, seqs, c), atol=1e-12)
    assert no_move.max() < 1e-3
    np.testing.assert_allclose(weights, probs)
    codes, weights, by_concept, pruned = rollout_concepts(model, state, seqs, probs, observation_var=1e-8, min_prob=0.1)
    assert codes.tolist() == [Concept.EASY_MOVE] and by_concept.shape == (1, 16, config.horizon, 9)
    np.testing.assert_allclose(pruned, no_move, atol=1e-9)


class JammingToy(ToyModel):
    """The toy, but an "easy" block jams (stays, force climbs) when pushed at |phi| > 0.2."""

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        assert concepts is not None
        jam = (np.asarray(concepts) == Concept.EASY_MOVE) & (np.abs(actions[:, 0]) > 0.2)
        c = np.where(jam, int(Concept.NO_MOVE), concepts)
        return super().predict(states, actions, c)


def test_predicted_no_move_rises_for_actions_under_which_the_block_would_look_stuck() -> None:
    config = MPCConfig(samples=200, hold_fraction=1.0, max_heading=0.35)  # headings that jam the toy block
    seqs = sample_sequences(np.zeros(2), config, np.random.default_rng(0))
    probs = np.array([0.01, 0.04, 0.9, 0.05])
    *_, no_move = rollout_concepts(JammingToy(), contact_state(), seqs, probs, observation_var=1e-4)
    jams = np.abs(seqs[:, 0, 0]) > 0.2
    clear = np.abs(seqs[:, 0, 0]) < 0.15
    assert jams.sum() > 20 and clear.sum() > 20
    assert no_move[jams, -1].min() > 0.8
    assert no_move[clear, -1].max() < 0.1
    picked = plan(
        JammingToy(),
        contact_state(),
        np.array([0.3, 0.0]),
        config,
        np.random.default_rng(0),
        probs=probs,
        observation_var=1e-4,
        no_move_weight=3.0,
    )
    assert abs(picked.action[0]) <= 0.2, "the no-move cost steers away from the jamming headings"


def test_a_concept_model_needs_a_concept() -> None:
    with pytest.raises(ValueError, match="needs a concept"):
        MPCPolicy(ToyModel())
