"""The one interface every dynamics model of this lab implements.

A dynamics model predicts the distribution of the next state ``s_{t+1}`` (9 numbers,
:data:`jenga_core.primitives.records.STATE_FIELDS`, push frame, SI units) from the state
``s_t`` (9,), the action ``a_t`` (3,) and, for models of the hierarchy (HMA), the concept
``c_t`` (a :class:`~jenga_core.concepts.concept.Concept` code). Models that do not use
concepts (the baselines) ignore the argument. Every model passes
:func:`jenga_core.testing.check_dynamics_model`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, Self, runtime_checkable

import numpy as np

from jenga_core.models.transitions import TransitionSet


@dataclass(frozen=True)
class StatePrediction:
    """A Gaussian predictive distribution over ``s_{t+1}``, independent per component.

    ``mean`` and ``std`` have shape (n, 9) (STATE_FIELDS order, SI units); ``std`` includes
    the model's uncertainty about itself and the noise of the transition.
    """

    mean: np.ndarray
    std: np.ndarray

    def sample(self, rng: np.random.Generator, n_samples: int = 1) -> np.ndarray:
        """Draws from the distribution, shape (n_samples, n, 9)."""
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        return self.mean + self.std * rng.standard_normal((n_samples, *self.mean.shape))

    def log_likelihood(self, observed: np.ndarray, extra_var: np.ndarray | float = 0.0) -> np.ndarray:
        """Log density of ``observed`` (n, 9) per row, (n,); ``extra_var`` (9,) or scalar is added
        to the predictive variance (observation noise)."""
        var = self.std**2 + extra_var
        r = observed - self.mean
        return np.asarray(-0.5 * np.sum(r * r / var + np.log(2.0 * np.pi * var), axis=-1))


@runtime_checkable
class DynamicsModel(Protocol):
    """Predicts ``s_{t+1}`` from ``(s_t, a_t[, c_t])``: fit, predict, sample, save, load."""

    uses_concepts: bool
    """Whether predictions depend on the concept argument."""

    def fit(self, data: TransitionSet) -> None:
        """Learn from transitions (``data.concepts`` must be labelled if ``uses_concepts``).
        Deterministic for a given config seed and data."""
        ...

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        """The predictive distribution for each row: ``states`` (n, 9), ``actions`` (n, 3),
        ``concepts`` (n,) integer Concept codes (required if ``uses_concepts``)."""
        ...

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        """Draws of ``s_{t+1}`` from the predictive distribution, shape (n_samples, n, 9)."""
        ...

    def save(self, path: Path) -> None:
        """Write the fitted model to one file (no pickle)."""
        ...

    @classmethod
    def load(cls, path: Path) -> Self:
        """Read a model written by :meth:`save`; raises ValueError on a corrupt or foreign file."""
        ...


@runtime_checkable
class MeanPredictor(Protocol):
    """An optional capability of a dynamics model: the predictive mean alone, faster than
    :meth:`DynamicsModel.predict` (the MPC rolls out the mean of hundreds of rows a decision).
    :func:`jenga_core.testing.check_dynamics_model` checks that it agrees with ``predict``."""

    def predict_mean(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> np.ndarray:
        """The mean of :meth:`DynamicsModel.predict` (n, 9), to within float32 rounding."""
        ...


def mean_predictor(model: DynamicsModel) -> Callable[[np.ndarray, np.ndarray, np.ndarray | None], np.ndarray]:
    """The function ``(states, actions, concepts) -> mean of s_{t+1}`` (n, 9) of ``model``: its
    :class:`MeanPredictor` path when it has one, else ``predict(...).mean``."""
    if isinstance(model, MeanPredictor):
        return model.predict_mean
    return lambda states, actions, concepts: model.predict(states, actions, concepts).mean
