"""The HMA model: trained from exploration samples, saved and loaded; and the shipped model,
which must recognise a stuck and an easy block (the paper's Fig. 5) and play."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAController
from jenga_core.game.movability import example_pushes
from jenga_core.game.play import PlayConfig, play_game
from jenga_core.inference.belief import InferenceConfig, noisy_buffer
from jenga_core.inference.exact import ExactInference
from jenga_core.models.bnn import BNNConfig
from jenga_core.models.hma import HMAModel, TrainConfig, train_hma
from jenga_core.models.physics_checks import friction_cone
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import PushRecord
from jenga_core.testing import synthetic_transitions

SHIPPED = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"


@pytest.fixture(scope="module")
def shipped() -> HMAModel:
    return HMAModel.load(SHIPPED)


@pytest.fixture(scope="module")
def fig5_pushes() -> tuple[PushRecord, PushRecord]:
    return example_pushes(1000)


def test_training_learns_concepts_then_dynamics_and_round_trips(tmp_path: Path) -> None:
    data = synthetic_transitions(np.random.default_rng(0), pushes=24)
    unlabelled = TransitionSet.from_arrays(data.states, data.actions, data.next_states, push=data.push)
    model, report = train_hma(unlabelled, TrainConfig(dynamics=BNNConfig(iterations=300, weight_draws=4)))
    assert report.samples == len(data) and sum(report.concept_counts.values()) == len(data)
    assert {"no block", "no move"} <= set(report.concepts_found)
    folder = model.save(tmp_path / "m")
    back = HMAModel.load(folder)
    s, a = data.states[:20], data.actions[:20]
    c = model.concepts.classify(data.features()[:20])
    np.testing.assert_array_equal(back.concepts.classify(data.features()[:20]), c)
    np.testing.assert_allclose(back.dynamics.predict(s, a, c).mean, model.dynamics.predict(s, a, c).mean)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["report"]["samples"] == len(data)


def test_loading_something_else_fails_clearly(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not an HMA model folder"):
        HMAModel.load(tmp_path / "missing")
    (tmp_path / "manifest.json").write_text('{"format": "other"}')
    with pytest.raises(ValueError, match="is not an HMA model"):
        HMAModel.load(tmp_path)


def test_the_shipped_model_is_small_and_has_all_four_concepts(shipped: HMAModel) -> None:
    size = sum(p.stat().st_size for p in SHIPPED.iterdir())
    assert size < 400_000
    assert shipped.concepts.complete
    assert shipped.manifest["report"]["samples"] == 1000


@pytest.mark.parametrize(("case", "concept"), [(0, Concept.NO_MOVE), (1, Concept.EASY_MOVE)])
def test_figure_5_the_belief_ends_on_the_blocks_concept(
    shipped: HMAModel, fig5_pushes: tuple[PushRecord, PushRecord], case: int, concept: Concept
) -> None:
    """A stuck block's belief ends on "no move", an easy block's on "easy move", seen through
    the sensors' noise; both start on "no block" once the finger moves without touching."""
    config = InferenceConfig()
    engine = ExactInference(shipped.dynamics, config)
    record = fig5_pushes[case]
    for seed in range(3):
        buffer = noisy_buffer(
            TransitionSet.from_pushes([record]), config.observation_std(), np.random.default_rng(seed)
        )
        assert engine.posterior(buffer.prefix(3)).most_likely == Concept.NO_BLOCK
        final = engine.posterior(buffer)
        assert final.most_likely == concept and final.prob(concept) > 0.7, final.probs


def test_the_shipped_model_plays_a_game(shipped: HMAModel) -> None:
    controller = HMAController(shipped.dynamics, ExactInference(shipped.dynamics))
    game = play_game(1000, controller, PlayConfig(max_pushes=3))
    assert len(game.pushes) == 3
    assert all(trace is not None and trace.shape[1] == 4 for trace in game.belief_traces)
    assert game.score <= game.placed <= len(game.extractions)


def test_figure_4a_the_shipped_models_forces_lie_in_the_friction_cone(
    shipped: HMAModel, fig5_pushes: tuple[PushRecord, PushRecord]
) -> None:
    data = TransitionSet.from_pushes(fig5_pushes)
    figures = friction_cone(shipped.dynamics, data.labelled_by(shipped.concepts))
    assert figures.rows > 10
    assert figures.inside > 0.9, figures
