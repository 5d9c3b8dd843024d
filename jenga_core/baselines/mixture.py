"""The paper's mixture-of-regressions baseline (Materials and Methods, "Baseline models"):

    p(s_{t+1, j} | s_t, a_t) = sum_i pi_i(delta_i, s_t, a_t) N(s_{t+1, j} | alpha_i^T s_t + beta_i^T a_t, sigma_i^2)

a mixture of linear-Gaussian experts whose weights depend on the input (softmax gating over
``(s_t, a_t)``), one mixture per output variable ``j`` (the 9 STATE_FIELDS), fitted by
expectation-maximisation, the number of components ``H`` chosen per output by 5-fold
cross-validation on held-out log likelihood. No concepts: ``uses_concepts`` is False.

Inputs: ``(s_t, a_t)`` (12 numbers) standardised with the training data's mean and standard
deviation, plus a constant 1 (an intercept, because the inputs are centred). Target: the
standardised change ``(s_{t+1, j} - s_{t, j} - y_mean_j) / y_scale_j``. With ``s_t`` among the
expert's inputs this is the paper's model exactly (its ``alpha_i`` is ours plus the unit vector
of ``j``); only the small ridge penalty differs, which shrinks an expert towards "no change"
rather than towards ``s_{t+1} = 0``.

The fit (:mod:`jenga_core.baselines.mixture_fit`): per output, the number of components by
cross-validation over whole pushes, then EM on all the data. This module holds the model: its
standardisation, its :class:`~jenga_core.models.protocol.DynamicsModel` interface and its file.

Prediction: :meth:`MixtureOfRegressions.predict` returns the moment-matched Gaussian of each
output's mixture (its mean and standard deviation; fields independent), so it fits
:class:`~jenga_core.models.protocol.StatePrediction`; :meth:`MixtureOfRegressions.sample` draws
from the mixture itself (a component by its gating weight, then its Gaussian). Gating weights
under ``min_weight`` are dropped in both (and in the held-out scores of the cross-validation).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Self

import numpy as np

from jenga_core.baselines.mixture_fit import (
    Mixture,
    MixtureConfig,
    Statistics,
    choose_components,
    fit_em,
    push_folds,
)
from jenga_core.models.model_file import read_model_file, write_model_file
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ACTION_DIM, BATCH_NDIM, STATE_DIM, STATE_FIELDS

__all__ = ["FORMAT_VERSION", "INPUT_DIM", "MODEL_KIND", "FitDiagnostics", "MixtureConfig", "MixtureOfRegressions"]

FORMAT_VERSION = 1
"""Version of the file :meth:`MixtureOfRegressions.save` writes."""
MODEL_KIND = "mixture_of_regressions"
"""The ``model_kind`` entry of a mixture-of-regressions file's metadata."""

INPUT_DIM = STATE_DIM + ACTION_DIM
"""State and action, 12 numbers; the design matrix adds a constant column."""
_DESIGN_DIM = INPUT_DIM + 1
_MIN_SCALE = 1e-9
"""An input column with a smaller standard deviation (the retract flag v, always 0) is only
centred; an output whose change never varies gets this scale and a single component."""


@dataclass(frozen=True)
class FitDiagnostics:
    """What a fit did: ``cv_loglik`` (9, len(components)) the mean held-out log likelihood per row
    of each candidate for each output (standardised units; NaN where not computed), ``components``
    (9,) the chosen counts, ``seconds`` the wall time, ``rows`` the transitions fitted."""

    cv_loglik: np.ndarray
    components: tuple[int, ...]
    seconds: float
    rows: int


@dataclass(frozen=True)
class _Scaling:
    """Standardisation from the training data: inputs ``(x - x_mean) / x_scale`` (12,) for state
    and action; outputs ``delta = y_mean + y_scale * y`` (9,) with delta = s_{t+1} - s_t."""

    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray


@dataclass
class MixtureOfRegressions:
    """The mixture-of-regressions baseline: per output, a softmax-gated mixture of linear-Gaussian
    experts over ``(s_t, a_t)``. A :class:`jenga_core.models.protocol.DynamicsModel`; concepts
    are ignored."""

    config: MixtureConfig = field(default_factory=MixtureConfig)
    uses_concepts: bool = field(default=False, init=False)
    diagnostics: FitDiagnostics | None = None
    _scaling: _Scaling | None = None
    _mixtures: tuple[Mixture, ...] | None = None
    on_output: Callable[[int, int], None] | None = field(default=None, repr=False, compare=False)
    """Told ``(outputs done, 9)`` after each output's mixture is fitted (progress); an exception
    it raises stops the fit."""

    # -- fitting ---------------------------------------------------------------------------

    def fit(self, data: TransitionSet) -> None:
        """Choose each output's number of components by cross-validation, then fit it by EM on
        all of ``data``. Deterministic for a config seed; concepts are not needed."""
        if len(data) == 0:
            raise ValueError("MixtureOfRegressions.fit needs at least one transition, got an empty TransitionSet")
        t0 = time.perf_counter()
        raw = np.concatenate([data.states, data.actions], axis=1)
        delta = data.next_states - data.states
        x_std = raw.std(axis=0)
        y_std = delta.std(axis=0)
        scaling = _Scaling(
            x_mean=raw.mean(axis=0),
            x_scale=np.where(x_std > _MIN_SCALE, x_std, 1.0),
            y_mean=delta.mean(axis=0),
            y_scale=np.where(y_std > _MIN_SCALE, y_std, _MIN_SCALE),
        )
        design = _design(scaling, data.states, data.actions)
        y = (delta - scaling.y_mean) / scaling.y_scale
        folds = push_folds(data.push, self.config.folds, self.config.seed)
        cfg = self.config
        mixtures: list[Mixture] = []
        cv = np.full((STATE_DIM, len(cfg.components)), np.nan)
        for j in range(STATE_DIM):
            rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, j]))
            if y_std[j] <= _MIN_SCALE:
                mixtures.append(_constant())
            else:
                h, cv[j] = choose_components(cfg, design, y[:, j], folds, rng)
                mixtures.append(fit_em(cfg, Statistics.of(design, y[:, j]), np.ones((1, len(data))), h, rng)[0])
            if self.on_output is not None:
                self.on_output(j + 1, STATE_DIM)
        self._scaling = scaling
        self._mixtures = tuple(mixtures)
        self.diagnostics = FitDiagnostics(
            cv_loglik=cv,
            components=tuple(m.components for m in mixtures),
            seconds=time.perf_counter() - t0,
            rows=len(data),
        )

    @property
    def components(self) -> tuple[int, ...]:
        """The number of components of each output's mixture (9,), STATE_FIELDS order."""
        if self._mixtures is None:
            raise RuntimeError("MixtureOfRegressions is not fitted: call fit() or load() first")
        return tuple(m.components for m in self._mixtures)

    # -- prediction ------------------------------------------------------------------------

    def _parts(
        self, states: np.ndarray, actions: np.ndarray
    ) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
        """Validated inputs -> (states (n, 9), per output (gating (n, H), means (n, H), sigma (H,)))."""
        if self._mixtures is None or self._scaling is None:
            raise RuntimeError("MixtureOfRegressions is not fitted: call fit() or load() first")
        states, actions = _check_inputs(states, actions)
        design = _design(self._scaling, states, actions)
        return states, [(*m.parts(design, self.config.min_weight), m.sigma) for m in self._mixtures]

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        """Moment-matched Gaussian of ``s_{t+1}``: ``states`` (n, 9), ``actions`` (n, 3);
        ``concepts`` is ignored. Mean and std (n, 9), SI units, push frame."""
        states, parts = self._parts(states, actions)
        assert self._scaling is not None
        mean_std = np.empty_like(states)
        sd_std = np.empty_like(states)
        for j, (pi, mu, sigma) in enumerate(parts):
            m = np.sum(pi * mu, axis=1)
            mean_std[:, j] = m
            sd_std[:, j] = np.sqrt(np.sum(pi * (sigma**2 + (mu - m[:, None]) ** 2), axis=1))
        mean = states + self._scaling.y_mean + self._scaling.y_scale * mean_std
        return StatePrediction(mean=mean, std=self._scaling.y_scale * sd_std)

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        """Draws of ``s_{t+1}`` (n_samples, n, 9) from each output's mixture: a component by its
        (pruned) gating weight, then that expert's Gaussian; outputs independent, the component
        choices stratified over the draws. ``concepts`` is ignored."""
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        states, parts = self._parts(states, actions)
        assert self._scaling is not None
        n = len(states)
        # The component choices of the n_samples draws of one cell are stratified (Latin
        # hypercube): draw s takes u = (stratum + U) / n_samples with the strata in random order,
        # so each draw is exactly from the mixture and a component of weight pi is picked
        # n_samples * pi times give or take one.
        strata = np.argsort(rng.random((n_samples, n, STATE_DIM)), axis=0)
        u = (strata + rng.random((n_samples, n, STATE_DIM))) / n_samples
        z = rng.standard_normal((n_samples, n, STATE_DIM))
        draws = np.empty((n_samples, n, STATE_DIM))
        rows = np.arange(n)[None, :]
        for j, (pi, mu, sigma) in enumerate(parts):
            cum = np.cumsum(pi, axis=1)
            k = np.minimum(np.sum(u[:, :, j, None] > cum[None, :, :], axis=2), len(sigma) - 1)
            draws[:, :, j] = mu[rows, k] + sigma[k] * z[:, :, j]
        return np.asarray(states[None] + self._scaling.y_mean + self._scaling.y_scale * draws)

    # -- files -----------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Write the fitted model to one ``.npz`` file: per output ``gate_j``, ``coef_j`` (13, H_j)
        and ``sigma_j`` (H_j,), and a JSON ``metadata`` entry (format version, model kind, config,
        field names, standardisation, components, the target)."""
        if self._mixtures is None or self._scaling is None:
            raise RuntimeError("MixtureOfRegressions is not fitted: nothing to save")
        meta: dict[str, Any] = {
            "config": asdict(self.config),
            "target": "delta",
            "components": [m.components for m in self._mixtures],
            "standardisation": {k: v.tolist() for k, v in asdict(self._scaling).items()},
        }
        arrays: dict[str, np.ndarray] = {}
        for j, m in enumerate(self._mixtures):
            arrays |= {f"gate_{j}": m.gate, f"coef_{j}": m.coef, f"sigma_{j}": m.sigma}
        if self.diagnostics is not None:
            d = self.diagnostics
            meta["fit"] = {"seconds": d.seconds, "rows": d.rows}
            arrays["cv_loglik"] = d.cv_loglik
        write_model_file(path, MODEL_KIND, FORMAT_VERSION, meta, arrays)

    @classmethod
    def load(cls, path: Path) -> Self:
        """Read a model written by :meth:`save`. Raises ValueError on a corrupt file, another
        model's file or another format version."""
        meta, arrays = read_model_file(path, MODEL_KIND, FORMAT_VERSION, "MixtureOfRegressions")
        try:
            cfg = dict(meta["config"])
            cfg["components"] = tuple(int(h) for h in cfg["components"])
            config = MixtureConfig(**cfg)
            std = meta["standardisation"]
            scaling = _Scaling(
                **{k: np.asarray(std[k], dtype=float) for k in ("x_mean", "x_scale", "y_mean", "y_scale")}
            )
            mixtures = tuple(
                Mixture(
                    gate=arrays[f"gate_{j}"].astype(float),
                    coef=arrays[f"coef_{j}"].astype(float),
                    sigma=arrays[f"sigma_{j}"].astype(float),
                )
                for j in range(STATE_DIM)
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: incomplete MixtureOfRegressions file ({exc!r})") from exc
        _check_shapes(scaling, mixtures, path)
        model = cls(config=config)
        model._scaling = scaling
        model._mixtures = mixtures
        fit = meta.get("fit")
        if isinstance(fit, dict):
            model.diagnostics = FitDiagnostics(
                cv_loglik=arrays["cv_loglik"].astype(float)
                if "cv_loglik" in arrays
                else np.full((STATE_DIM, len(config.components)), np.nan),
                components=tuple(m.components for m in mixtures),
                seconds=float(fit.get("seconds", float("nan"))),
                rows=int(fit.get("rows", 0)),
            )
        return model


# -- helpers of this model ---------------------------------------------------------------------


def _check_inputs(states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != BATCH_NDIM or states.shape[1] != STATE_DIM:
        raise ValueError(f"states must have shape (n, {STATE_DIM}), got {states.shape}")
    n = states.shape[0]
    if actions.shape != (n, ACTION_DIM):
        raise ValueError(f"actions must have shape ({n}, {ACTION_DIM}), got {actions.shape}")
    return states, actions


def _design(scaling: _Scaling, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Design matrix (n, 13): standardised state and action, then a constant 1."""
    x = np.empty((len(states), _DESIGN_DIM))
    x[:, :STATE_DIM] = states
    x[:, STATE_DIM:INPUT_DIM] = actions
    x[:, :INPUT_DIM] -= scaling.x_mean
    x[:, :INPUT_DIM] /= scaling.x_scale
    x[:, INPUT_DIM] = 1.0
    return x


def _constant() -> Mixture:
    """The mixture of an output that never varies: one expert, zero change, unit noise (the
    output scale is then tiny, so the SI std is too)."""
    return Mixture(gate=np.zeros((_DESIGN_DIM, 1)), coef=np.zeros((_DESIGN_DIM, 1)), sigma=np.ones(1))


def _check_shapes(scaling: _Scaling, mixtures: tuple[Mixture, ...], path: Path) -> None:
    for j, m in enumerate(mixtures):
        h = m.sigma.shape[0] if m.sigma.ndim == 1 else -1
        if h < 1 or m.gate.shape != (_DESIGN_DIM, h) or m.coef.shape != (_DESIGN_DIM, h):
            raise ValueError(
                f"{path}: output {STATE_FIELDS[j]} has shapes gate {m.gate.shape}, coef {m.coef.shape}, "
                f"sigma {m.sigma.shape}; expected ({_DESIGN_DIM}, H), ({_DESIGN_DIM}, H), (H,)"
            )
        if not (np.isfinite(m.gate).all() and np.isfinite(m.coef).all() and np.all(m.sigma > 0)):
            raise ValueError(f"{path}: output {STATE_FIELDS[j]} has non-finite coefficients or a non-positive sigma")
    for name, v in asdict(scaling).items():
        if v.shape != ((INPUT_DIM,) if name.startswith("x") else (STATE_DIM,)):
            raise ValueError(f"{path}: standardisation {name} has shape {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError(f"{path}: non-finite standardisation {name}")
