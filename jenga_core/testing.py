"""A public checker for dynamics models, in the spirit of gymnasium's ``check_env``.

:func:`check_dynamics_model` takes a factory of an unfitted model (and optionally data; else it
builds a small synthetic :class:`~jenga_core.models.transitions.TransitionSet` with
:func:`synthetic_transitions`) and checks the :class:`~jenga_core.models.protocol.DynamicsModel`
protocol end to end. It raises :class:`ModelCheckError` (an AssertionError) saying what is wrong.
"""

from __future__ import annotations

import functools
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.models.protocol import DynamicsModel, MeanPredictor, StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM, STATE_FIELDS, StateIndex


class ModelCheckError(AssertionError):
    """A dynamics model failed :func:`check_dynamics_model`; the message says which check."""


@dataclass(frozen=True)
class SyntheticPhysics:
    """The toy physics of :func:`synthetic_transitions` (not the simulator; SI units).

    A push samples a block at a random layer (height ``q_z = layer_height * (layer + 0.5)``);
    the finger approaches in ``approach_steps`` 1 mm steps without contact (no block), then
    the block is stuck (force climbs ``stuck_rate`` N per mm to ``force_limit``, no motion) with
    probability ``stuck_fraction``, or it slides 1 mm per step against a resistance
    ``resistance_base - resistance_slope * q_z`` (newtons; easy move below ``easy_force``, else
    hard move), the tangential force inside the friction cone ``|f_y| <= mu * f_x``."""

    layers: int = 15
    layer_height: float = 0.015
    approach_steps: int = 4
    move_steps: int = 10
    stuck_fraction: float = 0.3
    stuck_rate: float = 0.6
    force_limit: float = 1.2
    resistance_base: float = 0.34
    resistance_slope: float = 1.0
    easy_force: float = 0.2
    mu: float = 0.42
    force_sd: float = 0.02
    position_sd: float = 0.0001


def synthetic_transitions(
    rng: np.random.Generator, pushes: int = 24, physics: SyntheticPhysics | None = None
) -> TransitionSet:
    """Concept-labelled transitions of ``pushes`` toy pushes (:class:`SyntheticPhysics`)."""
    ph = physics or SyntheticPhysics()
    states: list[np.ndarray] = []
    nexts: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    concepts: list[int] = []
    push_id: list[int] = []
    steps: list[int] = []
    layers: list[int] = []
    positions: list[int] = []
    for push in range(pushes):
        layer = int(rng.integers(ph.layers))
        position = int(rng.integers(3))
        s = np.zeros(STATE_DIM)
        s[StateIndex.Q_Z] = ph.layer_height * (layer + 0.5)
        w = float(rng.uniform(-0.006, 0.006))
        s[StateIndex.J_X] = -0.001 * (ph.approach_steps + 0.5)
        s[StateIndex.J_Y] = w
        stuck = bool(rng.random() < ph.stuck_fraction)
        resistance = ph.resistance_base - ph.resistance_slope * s[StateIndex.Q_Z]
        n_steps = ph.approach_steps + (3 if stuck else ph.move_steps)
        for step in range(n_steps):
            phi = float(rng.normal(0.0, 0.08))
            a = np.array([phi, w, 0.0])
            nxt = s.copy()
            nxt[StateIndex.J_X] += 0.001
            nxt[StateIndex.J_Y] += 0.001 * np.sin(phi)
            if step < ph.approach_steps:
                concept = Concept.NO_BLOCK
                nxt[StateIndex.F_X] = rng.normal(0.0, ph.force_sd)
                nxt[StateIndex.F_Y] = rng.normal(0.0, ph.force_sd)
            elif stuck:
                concept = Concept.NO_MOVE
                nxt[StateIndex.F_X] = min(max(s[StateIndex.F_X], 0.0) + ph.stuck_rate, ph.force_limit) + rng.normal(
                    0.0, ph.force_sd
                )
                nxt[StateIndex.F_Y] = nxt[StateIndex.F_X] * ph.mu * np.clip(rng.normal(0.0, 0.3), -0.8, 0.8)
                nxt[StateIndex.P] = s[StateIndex.P] + 0.0002
            else:
                concept = Concept.EASY_MOVE if resistance < ph.easy_force else Concept.HARD_MOVE
                nxt[StateIndex.Q_X] = s[StateIndex.Q_X] + 0.001 + rng.normal(0.0, ph.position_sd)
                nxt[StateIndex.Q_Y] = s[StateIndex.Q_Y] + 0.0005 * np.sin(phi)
                nxt[StateIndex.Q_THETA] = s[StateIndex.Q_THETA] + 0.2 * phi * 0.001 / 0.0375
                nxt[StateIndex.F_X] = resistance + rng.normal(0.0, ph.force_sd)
                nxt[StateIndex.F_Y] = nxt[StateIndex.F_X] * ph.mu * np.clip(rng.normal(0.0, 0.3) + phi, -0.8, 0.8)
            states.append(s)
            nexts.append(nxt)
            actions.append(a)
            concepts.append(int(concept))
            push_id.append(push)
            steps.append(step)
            layers.append(layer)
            positions.append(position)
            s = nxt
    return TransitionSet.from_arrays(
        np.array(states),
        np.array(actions),
        np.array(nexts),
        push=np.array(push_id),
        step=np.array(steps),
        layer=np.array(layers),
        position=np.array(positions),
        concepts=np.array(concepts),
    )


def _fail(model: object, what: str) -> ModelCheckError:
    return ModelCheckError(f"check_dynamics_model({type(model).__name__}): {what}")


def _expect_raises(
    model: object, errors: tuple[type[BaseException], ...], what: str, call: Callable[[], object]
) -> None:
    try:
        call()
    except errors:
        return
    except Exception as exc:
        names = "/".join(e.__name__ for e in errors)
        raise _fail(model, f"{what} should raise {names}, raised {type(exc).__name__}: {exc}") from exc
    names = "/".join(e.__name__ for e in errors)
    raise _fail(model, f"{what} should raise {names}, but it did not")


def _check_prediction(model: object, pred: object, n: int, what: str) -> StatePrediction:
    if not isinstance(pred, StatePrediction):
        raise _fail(model, f"{what} returned {type(pred).__name__}, not a StatePrediction")
    for name in ("mean", "std"):
        value = np.asarray(getattr(pred, name))
        if value.shape != (n, STATE_DIM):
            raise _fail(model, f"{what}: {name} has shape {value.shape}, expected {(n, STATE_DIM)}")
        if not np.isfinite(value).all():
            raise _fail(model, f"{what}: {name} has non-finite values")
    if not np.all(np.asarray(pred.std) > 0):
        raise _fail(model, f"{what}: std must be positive everywhere (min {np.min(pred.std)})")
    return pred


@dataclass(frozen=True)
class _Case:
    """The rows the checks predict: ``states`` (n, 9), ``actions`` (n, 3), ``concepts`` (n,) or
    None for a model without concepts."""

    states: np.ndarray
    actions: np.ndarray
    concepts: np.ndarray | None
    labels: np.ndarray

    @property
    def n(self) -> int:
        return len(self.states)

    def first(self) -> _Case:
        c = None if self.concepts is None else self.concepts[:1]
        return _Case(self.states[:1], self.actions[:1], c, self.labels[:1])


def check_dynamics_model(
    make_model: Callable[[], DynamicsModel],
    data: TransitionSet | None = None,
    *,
    workdir: Path | None = None,
    n_samples: int = 400,
    seed: int = 0,
) -> None:
    """Check a dynamics model end to end; raise :class:`ModelCheckError` saying what is wrong.

    ``make_model()`` must return a new unfitted model, the same configuration (seed) each
    call. ``data`` (labelled if the model uses concepts) defaults to
    :func:`synthetic_transitions`. Files are written under ``workdir`` (default: a temporary
    directory). Checks: the protocol; predict before fit raises; fit rejects empty data (and
    unlabelled data if it uses concepts); predictions are finite with positive std, shape
    (n, 9); they depend on the concept and require it (if it uses concepts); ``sample`` has
    shape (n_samples, n, 9), its mean and spread agree with ``predict`` and a seeded generator
    repeats it; a second fit gives the same predictions; ``predict_mean``, where the model has
    it, agrees with ``predict``'s mean; save then load gives identical predictions; loading a
    corrupt or truncated file raises ValueError; bad input shapes raise ValueError. The model
    is fitted twice.
    """
    if data is None:
        data = synthetic_transitions(np.random.default_rng(seed))
    model = make_model()
    if not isinstance(model, DynamicsModel):
        raise _fail(model, "is not a DynamicsModel (needs uses_concepts, fit, predict, sample, save, load)")
    if not isinstance(model.uses_concepts, bool):
        raise _fail(model, f"uses_concepts must be a bool, got {type(model.uses_concepts).__name__}")
    if model.uses_concepts and not data.labelled:
        raise ValueError("check_dynamics_model: the model uses concepts, so data must be labelled")
    rows = np.random.default_rng(seed).choice(len(data), size=min(64, len(data)), replace=False)
    case = _Case(
        data.states[rows],
        data.actions[rows],
        data.concepts[rows] if model.uses_concepts else None,
        data.concepts[rows],
    )
    _check_before_fit(model, make_model, data, case)
    model.fit(data)
    pred = _check_predict(model, case)
    if model.uses_concepts:
        _check_concepts(model, case, pred)
    draws = _check_sample(model, case, pred, n_samples, seed)
    _check_determinism(model, make_model, data, case, pred)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(workdir) if workdir is not None else Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        _check_files(model, case, pred, draws=draws, folder=folder, seed=seed)
    _check_bad_inputs(model, case)


def _check_before_fit(
    model: DynamicsModel, make_model: Callable[[], DynamicsModel], data: TransitionSet, case: _Case
) -> None:
    _expect_raises(
        model,
        (RuntimeError, ValueError),
        "predict before fit",
        lambda: model.predict(case.states, case.actions, case.concepts),
    )
    empty = data.take(np.zeros(len(data), dtype=bool))
    _expect_raises(model, (ValueError,), "fit on an empty TransitionSet", lambda: make_model().fit(empty))
    if model.uses_concepts:
        unlabelled = data.with_concepts(np.full(len(data), -1))
        _expect_raises(model, (ValueError,), "fit on unlabelled transitions", lambda: make_model().fit(unlabelled))


def _check_predict(model: DynamicsModel, case: _Case) -> StatePrediction:
    pred = _check_prediction(model, model.predict(case.states, case.actions, case.concepts), case.n, "predict")
    one = case.first()
    single = _check_prediction(model, model.predict(one.states, one.actions, one.concepts), 1, "predict of 1 row")
    if not np.allclose(single.mean, pred.mean[:1], rtol=1e-9, atol=1e-12):
        raise _fail(model, "predict of one row differs from the same row predicted in a batch")
    if isinstance(model, MeanPredictor):
        _check_mean(model, case, pred)
    return pred


MEAN_TOLERANCE = 1e-3
"""How far ``predict_mean`` may be from ``predict``'s mean, in predictive standard deviations
(float32 arithmetic is about 1e-6 of them)."""
CONCEPT_SPREAD = 1e-3
"""Least a concept-using model's mean must move across concepts, in predictive standard deviations."""
SAMPLE_MEAN_Z = 6.0
"""Largest z-score of the samples' mean against ``predict``'s mean, per row and field (dimensionless)."""
SPREAD_MEDIAN_RANGE = (0.85, 1.15)
"""Closed range of the median ratio of the samples' std to ``predict``'s std (dimensionless)."""
SPREAD_RANGE = (0.5, 1.5)
"""Open range of every ratio of the samples' std to ``predict``'s std (dimensionless)."""


def _check_mean(model: MeanPredictor, case: _Case, pred: StatePrediction) -> None:
    mean = np.asarray(model.predict_mean(case.states, case.actions, case.concepts))
    if mean.shape != (case.n, STATE_DIM):
        raise _fail(model, f"predict_mean has shape {mean.shape}, expected {(case.n, STATE_DIM)}")
    gap = float(np.max(np.abs(mean - pred.mean) / pred.std))
    if not gap <= MEAN_TOLERANCE:
        raise _fail(model, f"predict_mean is {gap:.3g} predictive stds from predict's mean (at most {MEAN_TOLERANCE})")


def _check_concepts(model: DynamicsModel, case: _Case, pred: StatePrediction) -> None:
    spread = 0.0
    for c in Concept:
        other = model.predict(case.states, case.actions, np.full(case.n, int(c)))
        spread = max(spread, float(np.max(np.abs(other.mean - pred.mean) / pred.std)))
    if spread < CONCEPT_SPREAD:
        raise _fail(model, "uses_concepts is True but predictions do not depend on the concept")
    _expect_raises(
        model, (ValueError,), "predict without concepts", lambda: model.predict(case.states, case.actions, None)
    )
    bad_codes = np.full(case.n, N_CONCEPTS + 3)
    _expect_raises(
        model,
        (ValueError,),
        "predict with concept codes out of range",
        lambda: model.predict(case.states, case.actions, bad_codes),
    )
    _expect_raises(
        model,
        (ValueError,),
        "predict with concepts of the wrong length",
        lambda: model.predict(case.states, case.actions, case.labels[:-1]),
    )


def _check_sample(model: DynamicsModel, case: _Case, pred: StatePrediction, n_samples: int, seed: int) -> np.ndarray:
    def draw() -> np.ndarray:
        rng = np.random.default_rng(seed + 1)
        return np.asarray(model.sample(case.states, case.actions, case.concepts, rng, n_samples))

    draws = draw()
    if draws.shape != (n_samples, case.n, STATE_DIM):
        raise _fail(model, f"sample has shape {draws.shape}, expected {(n_samples, case.n, STATE_DIM)}")
    if not np.isfinite(draws).all():
        raise _fail(model, "sample has non-finite values")
    if not np.array_equal(draws, draw()):
        raise _fail(model, "sample with the same seeded generator gave different draws")
    z = (draws.mean(axis=0) - pred.mean) / (pred.std / np.sqrt(n_samples))
    if np.max(np.abs(z)) > SAMPLE_MEAN_Z:
        i, j = np.unravel_index(np.argmax(np.abs(z)), z.shape)
        raise _fail(model, f"sample mean disagrees with predict mean (row {i}, {STATE_FIELDS[j]}: z = {z[i, j]:.1f})")
    ratio = draws.std(axis=0) / pred.std
    (median_low, median_high), (low, high) = SPREAD_MEDIAN_RANGE, SPREAD_RANGE
    if not median_low <= np.median(ratio) <= median_high or not np.all((ratio > low) & (ratio < high)):
        raise _fail(
            model,
            f"sample spread disagrees with predict std (ratio median {np.median(ratio):.2f}, "
            f"range {ratio.min():.2f}..{ratio.max():.2f})",
        )
    return draws


def _check_determinism(
    model: DynamicsModel,
    make_model: Callable[[], DynamicsModel],
    data: TransitionSet,
    case: _Case,
    pred: StatePrediction,
) -> None:
    twin = make_model()
    twin.fit(data)
    twin_pred = twin.predict(case.states, case.actions, case.concepts)
    if not (
        np.allclose(twin_pred.mean, pred.mean, rtol=1e-9, atol=1e-12)
        and np.allclose(twin_pred.std, pred.std, rtol=1e-9, atol=1e-12)
    ):
        diff = float(np.max(np.abs(twin_pred.mean - pred.mean)))
        raise _fail(model, f"two fits of the same config on the same data differ (max |mean diff| {diff:.3g})")


def _check_files(
    model: DynamicsModel, case: _Case, pred: StatePrediction, *, draws: np.ndarray, folder: Path, seed: int
) -> None:
    path = folder / "model.check"
    model.save(path)
    if not path.is_file():
        raise _fail(model, f"save({path}) wrote no file at that path")
    loaded = type(model).load(path)
    if loaded.uses_concepts != model.uses_concepts:
        raise _fail(model, "the loaded model's uses_concepts differs")
    lp = loaded.predict(case.states, case.actions, case.concepts)
    if not (np.array_equal(lp.mean, pred.mean) and np.array_equal(lp.std, pred.std)):
        diff = float(np.max(np.abs(np.asarray(lp.mean) - pred.mean)))
        raise _fail(model, f"save then load changed the predictions (max |mean diff| {diff:.3g})")
    rng = np.random.default_rng(seed + 1)
    if not np.array_equal(np.asarray(loaded.sample(case.states, case.actions, case.concepts, rng, len(draws))), draws):
        raise _fail(model, "save then load changed the draws of sample")
    content = path.read_bytes()
    corrupt = {
        "random bytes": np.random.default_rng(seed).bytes(max(64, len(content) // 4)),
        "a truncated file": content[: len(content) // 2],
        "an empty file": b"",
    }
    for what, payload in corrupt.items():
        bad = folder / "corrupt.check"
        bad.write_bytes(payload)
        _expect_raises(model, (ValueError,), f"load of {what}", functools.partial(type(model).load, bad))


def _check_bad_inputs(model: DynamicsModel, case: _Case) -> None:
    one = case.first()
    bad_inputs = {
        "states of shape (n, 8)": (case.states[:, :-1], case.actions, case.concepts),
        "1-D states": (one.states[0], one.actions, one.concepts),
        f"actions of shape (n, {ACTION_DIM - 1})": (case.states, case.actions[:, :-1], case.concepts),
        "actions with fewer rows than states": (case.states, case.actions[:-1], case.concepts),
    }
    for what, (s, a, c) in bad_inputs.items():
        _expect_raises(model, (ValueError,), f"predict with {what}", functools.partial(model.predict, s, a, c))
        _expect_raises(
            model,
            (ValueError,),
            f"sample with {what}",
            functools.partial(model.sample, s, a, c, np.random.default_rng(0), 2),
        )
