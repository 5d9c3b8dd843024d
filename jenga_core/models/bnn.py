"""The paper's Bayesian neural network physics model (Materials and Methods, "Bayesian Neural
Network Motion Model"; Supplementary Materials, "Bayesian Neural Network Details").

Inputs: the state ``s_t`` (9, STATE_FIELDS), the action ``a_t`` (3, ACTION_FIELDS) and the
one-hot concept ``c_t`` (4, Concept order), 16 numbers. Output: a Gaussian over ``s_{t+1}``.
Internally the network predicts the standardised change ``(s_{t+1} - s_t - y_mean) / y_scale``
and the model returns the distribution of ``s_{t+1}`` in SI units, push frame.

Network: hidden layers (10, 7, 5) with tanh in the first layer only, the other layers (and the
output layer) linear, fully connected, with biases. Priors, per layer ``l``: a weight mean
``mu_l ~ N(0, 1)`` and a weight standard deviation ``sd_l ~ HalfNormal(1)``, weights
``w_l = mu_l + sd_l * z_l`` with ``z_l ~ N(0, 1)`` (non-centred), biases ``~ N(0, 1)``; the
observation noise ``sigma ~ HalfNormal(1)`` per output component (standardised units).

Trained with ADVI (``pm.fit(method="advi")``) from seeded random initial weights (the
all-zero default start stays at chance). After fitting, ``weight_draws`` weight sets are drawn
from the approximation once and kept as NumPy arrays: prediction never touches PyMC/PyTensor.
The predictive standard deviation is the spread of the draws' means plus the learned noise.
"""

from __future__ import annotations

import importlib
import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Self

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.models.model_file import read_model_file, write_model_file
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ACTION_DIM, ACTION_FIELDS, BATCH_NDIM, STATE_DIM, STATE_FIELDS

FORMAT_VERSION = 1
"""Version of the file :meth:`BayesianNN.save` writes."""
MODEL_KIND = "bayesian_nn"
"""The ``model_kind`` entry of a BNN file's metadata."""

INPUT_NAMES: tuple[str, ...] = (
    *(f"s.{name}" for name in STATE_FIELDS),
    *(f"a.{name}" for name in ACTION_FIELDS),
    *(f"c.{c.name.lower()}" for c in Concept),
)
"""Names of the network's 16 inputs (the ``"input"`` coordinate of the PyMC model)."""
INPUT_DIM = len(INPUT_NAMES)
_SCALED_INPUTS = STATE_DIM + ACTION_DIM
"""The first inputs (state and action) are standardised; the one-hot concept is not."""
_MIN_SCALE = 1e-9
"""An input column with a smaller standard deviation (e.g. the retract flag v, always 0) is only
centred; an output (change) column that never changes gets this scale, so its predicted std is tiny."""


@dataclass(frozen=True)
class BNNConfig:
    """How a :class:`BayesianNN` is built and trained."""

    hidden: tuple[int, ...] = (10, 7, 5)
    """Hidden layer widths; tanh in the first, linear in the others."""
    iterations: int = 10_000
    """ADVI iterations."""
    learning_rate: float = 0.01
    """Adam step size of ADVI."""
    minibatch_size: int = 1024
    """Data with more rows than this is fitted in minibatches of this many rows."""
    weight_draws: int = 32
    """Weight sets drawn from the fitted approximation and kept for prediction."""
    init_scale: float = 1.0
    """Initial non-centred weights ``z ~ N(0, init_scale / sqrt(fan_in))`` (seeded)."""
    init_sigma: float = 0.01
    """Initial standard deviation of every ADVI factor (the PyMC default, 0.69, and 0.1 learned
    the forces much worse on the toy physics: f_x RMSE 0.77 / 0.15 of "no change" at 0.1 / 0.01)."""
    seed: int = 0


@dataclass(frozen=True)
class FitDiagnostics:
    """What a fit did: ``elbo`` (iterations,) the ELBO at each ADVI iteration (nats, standardised
    units, a stochastic estimate), ``seconds`` the wall time of the whole fit (model build, compile,
    optimisation, draws), ``rows`` the number of transitions fitted."""

    elbo: np.ndarray
    seconds: float
    rows: int
    minibatch: bool


@dataclass(frozen=True)
class _Weights:
    """``weight_draws`` weight sets: ``weights[l]`` (K, fan_in, fan_out), ``biases[l]`` (K, fan_out),
    ``noise`` (K, 9) observation noise in standardised output units."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    noise: np.ndarray


@dataclass(frozen=True)
class _Scaling:
    """Standardisation computed from the training data: inputs ``(x - x_mean) / x_scale`` (12,)
    for state and action; outputs ``delta = y_mean + y_scale * net`` (9,) with delta = s_{t+1} - s_t."""

    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray


@dataclass
class BayesianNN:
    """The HMA physics model: a BNN over ``s_{t+1}`` given ``(s_t, a_t, c_t)``. A
    :class:`jenga_core.models.protocol.DynamicsModel`; concepts are required."""

    config: BNNConfig = field(default_factory=BNNConfig)
    uses_concepts: bool = field(default=True, init=False)
    diagnostics: FitDiagnostics | None = None
    _scaling: _Scaling | None = None
    _weights: _Weights | None = None
    _head: tuple[np.ndarray, np.ndarray] | None = None
    """The linear layers after the first, composed: (K, hidden_1, 9) and (K, 9)."""
    _fused: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    """The mean over draws as one wide network, float32: the first layers side by side on the
    standardised state and action (12, K * hidden_1), their biases plus each concept's one-hot
    row (4, K * hidden_1), the heads stacked and divided by K (K * hidden_1, 9), and the mean
    head bias (9,)."""
    on_iteration: Callable[[int, int], None] | None = field(default=None, repr=False, compare=False)
    """Told ``(iteration, iterations)`` every 100 ADVI iterations of :meth:`fit` (progress);
    an exception it raises stops the fit."""

    # -- fitting ---------------------------------------------------------------------------

    def fit(self, data: TransitionSet) -> None:
        """Fit by ADVI on ``data`` (labelled with concepts). Deterministic for a config seed."""
        if len(data) == 0:
            raise ValueError("BayesianNN.fit needs at least one transition, got an empty TransitionSet")
        if not data.labelled:
            unlabelled = int(np.sum(data.concepts < 0))
            raise ValueError(
                f"BayesianNN.fit needs concept-labelled transitions: {unlabelled} of {len(data)} rows are unlabelled"
            )
        if np.any(data.concepts >= N_CONCEPTS):
            raise ValueError(f"concept codes must be in [0, {N_CONCEPTS}), got max {int(data.concepts.max())}")
        t0 = time.perf_counter()
        raw = np.concatenate([data.states, data.actions], axis=1)
        x_mean = raw.mean(axis=0)
        x_std = raw.std(axis=0)
        delta = data.next_states - data.states
        y_mean = delta.mean(axis=0)
        y_std = delta.std(axis=0)
        scaling = _Scaling(
            x_mean=x_mean,
            x_scale=np.where(x_std > _MIN_SCALE, x_std, 1.0),
            y_mean=y_mean,
            y_scale=np.where(y_std > _MIN_SCALE, y_std, _MIN_SCALE),
        )
        x = _inputs(scaling, data.states, data.actions, data.concepts)
        y = (delta - scaling.y_mean) / scaling.y_scale
        weights, elbo, minibatch = _fit_advi(self.config, x, y, self.on_iteration)
        self._scaling = scaling
        self._set_weights(weights)
        self.diagnostics = FitDiagnostics(
            elbo=elbo, seconds=time.perf_counter() - t0, rows=len(data), minibatch=minibatch
        )

    def _set_weights(self, weights: _Weights) -> None:
        head_w = weights.weights[1]
        head_b = weights.biases[1]
        for w, b in zip(weights.weights[2:], weights.biases[2:], strict=True):
            head_b = head_b[:, None, :] @ w
            head_b = head_b[:, 0, :] + b
            head_w = head_w @ w
        self._weights = weights
        self._head = (np.ascontiguousarray(head_w), np.ascontiguousarray(head_b))
        k, fan_in, width = weights.weights[0].shape
        wide = weights.weights[0].transpose(1, 0, 2).reshape(fan_in, k * width)
        f32 = np.float32
        self._fused = (
            np.ascontiguousarray(wide[:_SCALED_INPUTS], dtype=f32),
            np.ascontiguousarray(wide[_SCALED_INPUTS:] + weights.biases[0].reshape(k * width), dtype=f32),
            np.ascontiguousarray(head_w.reshape(k * width, STATE_DIM) / k, dtype=f32),
            np.ascontiguousarray(head_b.mean(axis=0), dtype=f32),
        )

    # -- prediction ------------------------------------------------------------------------

    def _draw_outputs(
        self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Validated inputs -> (states (n, 9), draws' standardised means (K, n, 9), noise (K, 9))."""
        if self._weights is None or self._scaling is None or self._head is None:
            raise RuntimeError("BayesianNN is not fitted: call fit() or load() first")
        states, actions, concepts = _check_inputs(states, actions, concepts)
        x = _inputs(self._scaling, states, actions, concepts)
        w1 = self._weights.weights[0]
        b1 = self._weights.biases[0]
        hidden = _tanh(x @ w1 + b1[:, None, :])
        out = hidden @ self._head[0] + self._head[1][:, None, :]
        return states, out, self._weights.noise

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        """Predictive distribution of ``s_{t+1}``: ``states`` (n, 9), ``actions`` (n, 3), ``concepts``
        (n,) Concept codes (required). Mean and std (n, 9), SI units, push frame."""
        states, out, noise = self._draw_outputs(states, actions, concepts)
        assert self._scaling is not None
        mean_std = out.mean(axis=0)
        var_std = out.var(axis=0) + np.mean(noise**2, axis=0)
        mean = states + self._scaling.y_mean + self._scaling.y_scale * mean_std
        std = self._scaling.y_scale * np.sqrt(var_std)
        return StatePrediction(mean=mean, std=std)

    def predict_mean(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> np.ndarray:
        """The predictive mean of ``s_{t+1}`` alone, (n, 9), SI units, push frame: what the
        MPC's rollouts use. The draws' first layers run side by side as one wide layer and
        their linear heads as one matrix, in float32 (4 times faster than :meth:`predict`;
        within 1e-5 of its mean in standardised units)."""
        if self._fused is None or self._scaling is None:
            raise RuntimeError("BayesianNN is not fitted: call fit() or load() first")
        states, actions, concepts = _check_inputs(states, actions, concepts)
        w1, b1, head, bias = self._fused
        sc = self._scaling
        scaled = np.concatenate([states, actions], axis=1)
        scaled -= sc.x_mean
        scaled /= sc.x_scale
        hidden = scaled.astype(np.float32) @ w1
        hidden += b1[concepts]
        out = np.tanh(hidden, out=hidden) @ head
        out += bias
        return states + self._scaling.y_mean + self._scaling.y_scale * out

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        """Draws of ``s_{t+1}`` (n_samples, n, 9): each draw picks one weight set at random and
        adds its observation noise."""
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        states, out, noise = self._draw_outputs(states, actions, concepts)
        assert self._scaling is not None
        k = rng.integers(out.shape[0], size=(n_samples, out.shape[1]))
        rows = np.arange(out.shape[1])[None, :]
        draws = out[k, rows] + noise[k] * rng.standard_normal((n_samples, out.shape[1], STATE_DIM))
        return np.asarray(states[None] + self._scaling.y_mean + self._scaling.y_scale * draws)

    # -- files -----------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Write the fitted model to one ``.npz`` file: weight draws and a JSON ``metadata``
        entry (format version, model kind, config, field names, standardisation)."""
        if self._weights is None or self._scaling is None:
            raise RuntimeError("BayesianNN is not fitted: nothing to save")
        meta: dict[str, Any] = {
            "config": asdict(self.config),
            "concepts": [c.name for c in Concept],
            "input_names": list(INPUT_NAMES),
            "standardisation": {k: v.tolist() for k, v in asdict(self._scaling).items()},
        }
        arrays = {f"w{i + 1}": w for i, w in enumerate(self._weights.weights)}
        if self.diagnostics is not None:
            d = self.diagnostics
            meta["fit"] = {"seconds": d.seconds, "rows": d.rows, "minibatch": d.minibatch}
            arrays["elbo"] = np.asarray(d.elbo, dtype=np.float32)
        arrays |= {f"b{i + 1}": b for i, b in enumerate(self._weights.biases)}
        arrays["noise"] = self._weights.noise
        write_model_file(path, MODEL_KIND, FORMAT_VERSION, meta, arrays)

    @classmethod
    def load(cls, path: Path) -> Self:
        """Read a model written by :meth:`save`. Raises ValueError on a corrupt file, another
        model's file or another format version."""
        meta, arrays = read_model_file(path, MODEL_KIND, FORMAT_VERSION, "BayesianNN")
        try:
            cfg = dict(meta["config"])
            cfg["hidden"] = tuple(int(h) for h in cfg["hidden"])
            config = BNNConfig(**cfg)
            std = meta["standardisation"]
            scaling = _Scaling(
                **{k: np.asarray(std[k], dtype=float) for k in ("x_mean", "x_scale", "y_mean", "y_scale")}
            )
            n_layers = len(config.hidden) + 1
            weights = _Weights(
                weights=tuple(arrays[f"w{i + 1}"].astype(float) for i in range(n_layers)),
                biases=tuple(arrays[f"b{i + 1}"].astype(float) for i in range(n_layers)),
                noise=arrays["noise"].astype(float),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: incomplete BayesianNN file ({exc!r})") from exc
        _check_shapes(config, scaling, weights, path)
        model = cls(config=config)
        model._scaling = scaling
        model._set_weights(weights)
        fit = meta.get("fit")
        if isinstance(fit, dict):
            rows = int(fit.get("rows", 0))
            model.diagnostics = FitDiagnostics(
                elbo=arrays["elbo"].astype(float) if "elbo" in arrays else np.zeros(0),
                seconds=float(fit.get("seconds", float("nan"))),
                rows=rows,
                minibatch=bool(fit.get("minibatch", rows > config.minibatch_size)),
            )
        return model


# -- helpers of this model ---------------------------------------------------------------------


def _tanh(x: np.ndarray) -> np.ndarray:
    """tanh through exp (NumPy's exp is vectorised; np.tanh was 2x slower here), exact to 1 ulp-ish."""
    e = np.exp(-2.0 * np.abs(x))
    return np.copysign((1.0 - e) / (1.0 + e), x)


def _check_inputs(
    states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != BATCH_NDIM or states.shape[1] != STATE_DIM:
        raise ValueError(f"states must have shape (n, {STATE_DIM}), got {states.shape}")
    n = states.shape[0]
    if actions.shape != (n, ACTION_DIM):
        raise ValueError(f"actions must have shape ({n}, {ACTION_DIM}), got {actions.shape}")
    if concepts is None:
        raise ValueError("BayesianNN uses concepts: pass concepts (n,) Concept codes")
    codes = np.asarray(concepts)
    if codes.shape != (n,):
        raise ValueError(f"concepts must have shape ({n},), got {codes.shape}")
    if not np.issubdtype(codes.dtype, np.integer):
        if not np.all(np.equal(np.mod(codes, 1), 0)):
            raise ValueError("concepts must be integer Concept codes")
        codes = codes.astype(np.int64)
    if n and (codes.min() < 0 or codes.max() >= N_CONCEPTS):
        raise ValueError(f"concept codes must be in [0, {N_CONCEPTS}), got [{codes.min()}, {codes.max()}]")
    return states, actions, codes


def _inputs(scaling: _Scaling, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray) -> np.ndarray:
    """Network inputs (n, 16): standardised state and action, then the one-hot concept."""
    x = np.empty((len(states), INPUT_DIM))
    x[:, :STATE_DIM] = states
    x[:, STATE_DIM:_SCALED_INPUTS] = actions
    x[:, :_SCALED_INPUTS] -= scaling.x_mean
    x[:, :_SCALED_INPUTS] /= scaling.x_scale
    x[:, _SCALED_INPUTS:] = np.eye(N_CONCEPTS)[concepts]
    return x


def _layer_dims(hidden: tuple[int, ...]) -> list[tuple[str, str]]:
    names = ["input", *(f"hidden_{i + 1}" for i in range(len(hidden))), "state_field"]
    return list(itertools.pairwise(names))


def _check_shapes(config: BNNConfig, scaling: _Scaling, weights: _Weights, path: Path) -> None:
    sizes = [INPUT_DIM, *config.hidden, STATE_DIM]
    k = config.weight_draws
    for i, (w, b) in enumerate(zip(weights.weights, weights.biases, strict=True)):
        if w.shape != (k, sizes[i], sizes[i + 1]) or b.shape != (k, sizes[i + 1]):
            raise ValueError(f"{path}: layer {i + 1} has shapes {w.shape}, {b.shape}, not of config {config}")
    if weights.noise.shape != (k, STATE_DIM):
        raise ValueError(f"{path}: noise has shape {weights.noise.shape}, expected {(k, STATE_DIM)}")
    for name, v in asdict(scaling).items():
        if v.shape != ((_SCALED_INPUTS,) if name.startswith("x") else (STATE_DIM,)):
            raise ValueError(f"{path}: standardisation {name} has shape {v.shape}")
    arrays = [*weights.weights, *weights.biases, weights.noise, *asdict(scaling).values()]
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError(f"{path}: non-finite weights or standardisation")


def _every_100(on_iteration: Callable[[int, int], None], total: int) -> Callable[[Any, Any, int], None]:
    """A ``pm.fit`` callback telling ``on_iteration(i, total)`` every 100 iterations."""

    def callback(_approx: Any, _losses: Any, i: int) -> None:
        if i % 100 == 0 or i == total:
            on_iteration(i, total)

    return callback


def _fit_advi(
    config: BNNConfig, x: np.ndarray, y: np.ndarray, on_iteration: Callable[[int, int], None] | None = None
) -> tuple[_Weights, np.ndarray, bool]:
    """ADVI on standardised ``x`` (n, 16) and ``y`` (n, 9); returns the weight draws, the ELBO
    history and whether minibatches were used."""
    # PyMC loads (seconds) only when a model is fitted, never for prediction; it has no type stubs.
    pm: Any = importlib.import_module("pymc")
    pt: Any = importlib.import_module("pytensor.tensor")

    n = len(x)
    hidden = tuple(config.hidden)
    dims = _layer_dims(hidden)
    coords: dict[str, Any] = {
        "input": list(INPUT_NAMES),
        **{f"hidden_{i + 1}": np.arange(h) for i, h in enumerate(hidden)},
        "state_field": list(STATE_FIELDS),
    }
    minibatch = n > config.minibatch_size
    if not minibatch:
        coords["sample"] = np.arange(n)
    rng = np.random.default_rng(np.random.SeedSequence([config.seed, 7]))
    start: dict[str, np.ndarray] = {}
    with pm.Model(coords=coords):
        if minibatch:
            xb, yb = pm.Minibatch(x, y, batch_size=config.minibatch_size)
        else:
            xb = pm.Data("x", x, dims=("sample", "input"))
            yb = pm.Data("y", y, dims=("sample", "state_field"))
        act: Any = xb
        for layer, (d_in, d_out) in enumerate(dims, start=1):
            mu = pm.Normal(f"w{layer}_mu", 0.0, 1.0)
            sd = pm.HalfNormal(f"w{layer}_sd", 1.0)
            z = pm.Normal(f"w{layer}_z", 0.0, 1.0, dims=(d_in, d_out))
            w = pm.Deterministic(f"w{layer}", mu + sd * z, dims=(d_in, d_out))
            b = pm.Normal(f"b{layer}", 0.0, 1.0, dims=d_out)
            fan_in, fan_out = len(coords[d_in]), len(coords[d_out])
            start[f"w{layer}_z"] = rng.normal(0.0, config.init_scale / np.sqrt(fan_in), (fan_in, fan_out))
            start[f"w{layer}_mu"] = np.array(0.0)
            start[f"w{layer}_sd"] = np.array(1.0)
            start[f"b{layer}"] = np.zeros(fan_out)
            act = act @ w + b
            if layer == 1:
                act = pt.tanh(act)
        noise = pm.HalfNormal("noise", 1.0, dims="state_field")
        start["noise"] = np.ones(STATE_DIM)
        if minibatch:
            pm.Normal("delta", act, noise, observed=yb, total_size=n)
        else:
            pm.Normal("delta", act, noise, observed=yb, dims=("sample", "state_field"))
        start_sigma = {name: np.full_like(value, config.init_sigma, dtype=float) for name, value in start.items()}
        approx = pm.fit(
            n=config.iterations,
            method="advi",
            random_seed=config.seed,
            start=start,
            start_sigma={_value_name(name): s.ravel() for name, s in start_sigma.items()},
            obj_optimizer=pm.adam(learning_rate=config.learning_rate),
            progressbar=False,
            callbacks=[] if on_iteration is None else [_every_100(on_iteration, config.iterations)],
        )
        idata = approx.sample(draws=config.weight_draws, random_seed=config.seed + 1, return_inferencedata=True)
    post = idata.posterior
    n_layers = len(dims)
    weights = _Weights(
        weights=tuple(np.asarray(post[f"w{i + 1}"].values[0], dtype=float) for i in range(n_layers)),
        biases=tuple(np.asarray(post[f"b{i + 1}"].values[0], dtype=float) for i in range(n_layers)),
        noise=np.asarray(post["noise"].values[0], dtype=float),
    )
    return weights, -np.asarray(approx.hist, dtype=float), minibatch


def _value_name(name: str) -> str:
    """ADVI's ``start_sigma`` is keyed by value variables: HalfNormal ones are log-transformed."""
    return f"{name}_log__" if name.endswith("_sd") or name == "noise" else name
