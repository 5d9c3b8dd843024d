"""check_dynamics_model passes a correct toy model and fails on broken ones, saying why."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Self

import numpy as np
import pytest

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM
from jenga_core.testing import ModelCheckError, check_dynamics_model, synthetic_transitions


class LinearToy:
    """A correct toy DynamicsModel: least squares of s_{t+1} - s_t on (s, a, one-hot c, 1),
    Gaussian residuals."""

    uses_concepts = True
    kind = "linear_toy"

    def __init__(self) -> None:
        self.coef: np.ndarray | None = None
        self.sd: np.ndarray | None = None

    def _features(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None) -> np.ndarray:
        states = np.asarray(states, dtype=float)
        actions = np.asarray(actions, dtype=float)
        if states.ndim != 2 or states.shape[1] != STATE_DIM:
            raise ValueError(f"states shape {states.shape}")
        if actions.shape != (len(states), ACTION_DIM):
            raise ValueError(f"actions shape {actions.shape}")
        if concepts is None:
            raise ValueError("concepts required")
        codes = np.asarray(concepts)
        if codes.shape != (len(states),) or codes.min() < 0 or codes.max() >= N_CONCEPTS:
            raise ValueError("bad concepts")
        return np.concatenate([states, actions, np.eye(N_CONCEPTS)[codes], np.ones((len(states), 1))], axis=1)

    def fit(self, data: TransitionSet) -> None:
        if not data.labelled:
            raise ValueError("needs labelled, non-empty data")
        x = self._features(data.states, data.actions, data.concepts)
        y = data.next_states - data.states
        self.coef = np.linalg.lstsq(x, y, rcond=None)[0]
        self.sd = np.maximum((y - x @ self.coef).std(axis=0), 1e-6)

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        if self.coef is None or self.sd is None:
            raise RuntimeError("not fitted")
        x = self._features(states, actions, concepts)
        return StatePrediction(
            mean=np.asarray(states) + x @ self.coef, std=np.broadcast_to(self.sd, (len(x), STATE_DIM))
        )

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        p = self.predict(states, actions, concepts)
        return p.sample(rng, n_samples)

    def save(self, path: Path) -> None:
        assert self.coef is not None and self.sd is not None
        with Path(path).open("wb") as fh:
            np.savez(fh, meta=np.array(json.dumps({"kind": self.kind})), coef=self.coef, sd=self.sd)

    @classmethod
    def load(cls, path: Path) -> Self:
        try:
            with np.load(path, allow_pickle=False) as npz:
                if json.loads(str(npz["meta"]))["kind"] != cls.kind:
                    raise ValueError("another model's file")
                model = cls()
                model.coef, model.sd = npz["coef"], npz["sd"]
        except (OSError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"corrupt file: {exc}") from exc
        return model


class ForgetsOnLoad(LinearToy):
    @classmethod
    def load(cls, path: Path) -> Self:
        super().load(path)
        model = cls()
        model.coef, model.sd = np.zeros((STATE_DIM + ACTION_DIM + N_CONCEPTS + 1, STATE_DIM)), np.ones(STATE_DIM)
        return model


class ReturnsNaN(LinearToy):
    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        p = super().predict(states, actions, concepts)
        return StatePrediction(
            mean=np.where(np.asarray(concepts)[:, None] == Concept.NO_MOVE, np.nan, p.mean), std=p.std
        )


class WrongShape(LinearToy):
    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        p = super().predict(states, actions, concepts)
        return StatePrediction(mean=p.mean[:, :-1], std=p.std[:, :-1])


class IgnoresConcepts(LinearToy):
    def _features(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None) -> np.ndarray:
        return super()._features(states, actions, np.zeros(len(np.atleast_2d(states)), dtype=int))


class Unseeded(LinearToy):
    def fit(self, data: TransitionSet) -> None:
        super().fit(data)
        assert self.coef is not None
        self.coef = self.coef + np.random.default_rng().normal(0.0, 1e-3, self.coef.shape)


class SampleTooWide(LinearToy):
    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        return (
            2.0 * super().sample(states, actions, concepts, rng, n_samples)
            - self.predict(states, actions, concepts).mean
        )


class LoadsAnything(LinearToy):
    @classmethod
    def load(cls, path: Path) -> Self:
        try:
            return super().load(path)
        except ValueError:
            return cls()


class AcceptsBadShapes(LinearToy):
    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        s = np.zeros((len(states), STATE_DIM))
        s[:, : np.shape(states)[-1]] = np.atleast_2d(states)[:, :STATE_DIM]
        a = np.zeros((len(s), ACTION_DIM))
        k = min(len(s), len(np.atleast_2d(actions)))
        a[:k, : np.shape(actions)[-1]] = np.atleast_2d(actions)[:k]
        c = None if concepts is None else np.resize(np.asarray(concepts), len(s))
        return super().predict(s, a, c)


class PredictsUnfitted(LinearToy):
    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        if self.coef is None:
            n = len(states)
            return StatePrediction(mean=np.zeros((n, STATE_DIM)), std=np.ones((n, STATE_DIM)))
        return super().predict(states, actions, concepts)


@pytest.fixture(scope="module")
def data() -> TransitionSet:
    return synthetic_transitions(np.random.default_rng(3), pushes=20)


def test_synthetic_transitions_have_every_concept(data: TransitionSet) -> None:
    assert data.labelled
    assert set(np.unique(data.concepts)) == {int(c) for c in Concept}


def test_a_correct_toy_model_passes(data: TransitionSet, tmp_path: Path) -> None:
    check_dynamics_model(LinearToy, data, workdir=tmp_path)


def test_the_default_synthetic_data_is_used_without_data() -> None:
    check_dynamics_model(LinearToy)


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (ForgetsOnLoad, "save then load changed the predictions"),
        (ReturnsNaN, "non-finite"),
        (WrongShape, r"mean has shape \(\d+, 8\)"),
        (IgnoresConcepts, "do not depend on the concept"),
        (Unseeded, "two fits of the same config"),
        (SampleTooWide, "sample spread disagrees"),
        (LoadsAnything, "load of random bytes should raise ValueError"),
        (AcceptsBadShapes, "predict with .* should raise ValueError, but it did not"),
        (PredictsUnfitted, "predict before fit should raise"),
    ],
)
def test_a_broken_toy_model_fails_with_a_message(
    data: TransitionSet, tmp_path: Path, broken: Callable[[], LinearToy], message: str
) -> None:
    with pytest.raises(ModelCheckError, match=message):
        check_dynamics_model(broken, data, workdir=tmp_path)


def test_something_that_is_no_model_fails(data: TransitionSet) -> None:
    with pytest.raises(ModelCheckError, match="is not a DynamicsModel"):
        check_dynamics_model(object, data)  # type: ignore[arg-type]  # deliberately no model
