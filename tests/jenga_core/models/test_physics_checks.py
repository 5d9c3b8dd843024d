"""Fig. 4 physics checks: a BNN fitted on a toy physics (forces inside the cone, resistance
falling with height) reproduces both; a model that breaks the physics fails them."""

from __future__ import annotations

from pathlib import Path
from typing import Self

import numpy as np
import pytest

from jenga_core.models.bnn import BayesianNN, BNNConfig
from jenga_core.models.physics_checks import (
    FrictionConeConfig,
    friction_cone,
    plot_friction_cone,
    plot_resistance_height,
    resistance_height,
)
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import STATE_DIM, STATE_FIELDS
from jenga_core.testing import SyntheticPhysics, synthetic_transitions

FX = STATE_FIELDS.index("f_x")
FY = STATE_FIELDS.index("f_y")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def data() -> TransitionSet:
    return synthetic_transitions(np.random.default_rng(21), pushes=40)


@pytest.fixture(scope="module")
def model(data: TransitionSet) -> BayesianNN:
    bnn = BayesianNN(BNNConfig(iterations=3000, learning_rate=0.02))
    bnn.fit(data)
    return bnn


class PushesSideways:
    """A model that breaks Coulomb friction: the predicted tangential force equals the normal one."""

    uses_concepts = False

    def fit(self, data: TransitionSet) -> None:
        return None

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        mean = np.array(states, dtype=float)
        mean[:, FX] = 0.5
        mean[:, FY] = 0.5
        return StatePrediction(mean=mean, std=np.ones((len(mean), STATE_DIM)))

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        return np.repeat(self.predict(states, actions).mean[None], n_samples, axis=0)

    def save(self, path: Path) -> None:
        raise NotImplementedError

    @classmethod
    def load(cls, path: Path) -> Self:
        raise NotImplementedError


def test_predicted_forces_lie_in_the_friction_cone(model: BayesianNN, data: TransitionSet) -> None:
    figures = friction_cone(model, data)
    assert figures.measured_inside > 0.95
    assert figures.inside > 0.9
    assert all(inside > 0.8 for _, rows, inside in figures.per_concept if rows >= 20)


def test_a_model_against_coulomb_friction_fails_the_cone(data: TransitionSet) -> None:
    figures = friction_cone(PushesSideways(), data, FrictionConeConfig(mu=0.42, tolerance=0.05))
    assert figures.inside == 0.0


def test_predicted_resistance_falls_with_height(model: BayesianNN, data: TransitionSet) -> None:
    figures = resistance_height(model, data)
    true_slope = -SyntheticPhysics().resistance_slope
    assert figures.measured_rank_correlation < -0.7
    assert figures.rank_correlation < -0.7
    assert 0.5 * true_slope > figures.slope > 1.5 * true_slope


def test_figures_are_written_as_png(model: BayesianNN, data: TransitionSet, tmp_path: Path) -> None:
    cone = plot_friction_cone(model, data, tmp_path / "cone.png")
    resistance = plot_resistance_height(model, data, tmp_path / "resistance.png")
    assert cone == friction_cone(model, data)
    assert resistance == resistance_height(model, data)
    for name in ("cone.png", "resistance.png"):
        content = (tmp_path / name).read_bytes()
        assert content.startswith(PNG_MAGIC)
        assert len(content) > 10_000


def test_the_checks_need_labelled_data(model: BayesianNN, data: TransitionSet) -> None:
    unlabelled = data.with_concepts(np.full(len(data), -1))
    with pytest.raises(ValueError, match="labelled"):
        friction_cone(model, unlabelled)
    with pytest.raises(ValueError, match="labelled"):
        resistance_height(model, unlabelled)
