"""The paper's feed-forward network baseline (Materials and Methods, "Baseline models"): "This
model also uses (s_t, a_t) to predict s_{t+1}. The hidden layer nodes are fully connected layers
with ReLu activations ... a (11, 10, 9, 17) layout for the hidden layers ... the input is also
directly passed to the final layer. The network was trained in PyTorch with a learning rate of
0.01 and batch size of 100."

Network: inputs ``(s_t, a_t)`` (12 numbers) standardised with the training data's mean and
standard deviation; hidden layers (11, 10, 9, 17), fully connected with biases and ReLU; the
output layer is linear on the last hidden layer's 17 outputs concatenated with the 12 inputs
(the skip connection: "the input is also directly passed to the final layer"), 29 -> 9.
Target (``target``): by default the standardised change ``(s_{t+1} - s_t - y_mean) / y_scale``,
the prediction of ``s_{t+1}`` being ``s_t`` plus it; ``target="next_state"`` trains on the
standardised ``s_{t+1}`` itself, the paper's literal wording. On the real data (first 1,000
samples of an exploration, tested on its last 1,000, 4 seeds) the literal target predicted the
block height q_z 118 to 193 times worse than "no change" (a standardised ``s_{t+1}`` spans the
whole tower, so the unchanged height has to pass through the noisy net) and q_x, J_x, p worse
too; the change target was better than or level with it on every field. No concepts.

Training: Adam, learning rate 0.01, minibatches of 100 rows, mean squared error in standardised
units; 10% of the pushes (rows, when there are fewer than 10 pushes) are held out for early
stopping (the weights of the best validation epoch are kept, ``patience`` epochs without
improvement stop it). Seeded: the initial weights and the minibatch order come from one
``torch.Generator`` (the global torch seed is not touched), float64 on the CPU, deterministic.

Uncertainty: a deterministic network has no predictive distribution of its own; the predictive
standard deviation is the root-mean-square residual per output on the held-out validation rows
(on the training rows when there are too few rows to hold any out), the same for every input.
``sample`` draws that Gaussian.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, Self

import numpy as np
import torch
from torch import nn

from jenga_core.models.model_file import read_model_file, write_model_file
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ACTION_DIM, BATCH_NDIM, STATE_DIM

FORMAT_VERSION = 1
"""Version of the file :meth:`FeedForwardNet.save` writes."""
MODEL_KIND = "feedforward_nn"
"""The ``model_kind`` entry of a feed-forward network file's metadata."""

INPUT_DIM = STATE_DIM + ACTION_DIM
"""State and action, 12 numbers."""
_MIN_SCALE = 1e-9
"""An input column with a smaller standard deviation (the retract flag v, always 0) is only
centred; an output column that never varies gets this scale."""
_MIN_RESIDUAL = 1e-6
"""Floor of the predictive std in standardised output units (a perfectly fitted output)."""
_MIN_VALIDATION_ROWS = 10
"""Fewer rows than this are not split: the net trains on all and the std is the training residual."""
_MIN_VALIDATION_PUSHES = 10
"""With fewer pushes than this, the validation rows are drawn one by one, not as whole pushes."""


@dataclass(frozen=True)
class FeedForwardConfig:
    """How a :class:`FeedForwardNet` is built and trained."""

    hidden: tuple[int, ...] = (11, 10, 9, 17)
    """Hidden layer widths, ReLU after each; the last one's output is concatenated with the input."""
    learning_rate: float = 0.01
    """Adam step size."""
    batch_size: int = 100
    """Rows per minibatch."""
    max_epochs: int = 500
    """Passes over the training rows at most."""
    patience: int = 30
    """Early stopping: epochs without a better validation loss before training stops."""
    validation_fraction: float = 0.1
    """Share of the pushes held out for early stopping and the predictive std."""
    target: Literal["next_state", "delta"] = "delta"
    """What the network outputs (standardised): ``s_{t+1} - s_t`` or ``s_{t+1}`` (the paper's
    wording; much worse on the real data, see the module docstring)."""
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"FeedForwardConfig.hidden must be positive widths, got {self.hidden}")
        if self.batch_size < 1 or self.max_epochs < 1 or self.patience < 1:
            raise ValueError("FeedForwardConfig.batch_size, max_epochs and patience must be >= 1")
        if not 0.0 < self.validation_fraction < 1.0:
            raise ValueError(f"FeedForwardConfig.validation_fraction must be in (0, 1), got {self.validation_fraction}")
        if self.target not in ("next_state", "delta"):
            raise ValueError(f"FeedForwardConfig.target must be 'next_state' or 'delta', got {self.target!r}")
        if self.learning_rate <= 0:
            raise ValueError(f"FeedForwardConfig.learning_rate must be positive, got {self.learning_rate}")


@dataclass(frozen=True)
class FitDiagnostics:
    """What a fit did: ``train_loss`` and ``validation_loss`` (epochs,) the mean squared error per
    epoch (standardised units; validation NaN without a split), ``best_epoch`` the epoch whose
    weights were kept (0-based), ``seconds`` the wall time, ``rows`` the transitions fitted,
    ``validation_rows`` how many of them were held out."""

    train_loss: np.ndarray
    validation_loss: np.ndarray
    best_epoch: int
    seconds: float
    rows: int
    validation_rows: int


@dataclass(frozen=True)
class _Scaling:
    """Standardisation from the training data: inputs ``(x - x_mean) / x_scale`` (12,); outputs
    ``target = y_mean + y_scale * net`` (9,), the target being ``s_{t+1}`` or ``s_{t+1} - s_t``;
    ``residual`` (9,) the predictive std in standardised output units."""

    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray
    residual: np.ndarray


class SkipMLP(nn.Module):
    """ReLU layers of widths ``hidden`` on the input (n, 12); a linear output layer on the last
    hidden layer's output concatenated with the input, ``hidden[-1] + 12 -> 9``."""

    def __init__(self, hidden: tuple[int, ...]) -> None:
        super().__init__()
        sizes = (INPUT_DIM, *hidden)
        self.hidden = nn.ModuleList(nn.Linear(a, b, dtype=torch.float64) for a, b in itertools.pairwise(sizes))
        self.out = nn.Linear(hidden[-1] + INPUT_DIM, STATE_DIM, dtype=torch.float64)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x
        for layer in self.hidden:
            h = torch.relu(layer(h))
        return torch.as_tensor(self.out(torch.cat([h, x], dim=-1)))

    def initialise(self, generator: torch.Generator) -> None:
        """PyTorch's default initialisation (uniform within +-1/sqrt(fan_in) for weights and biases),
        drawn from ``generator``."""
        with torch.no_grad():
            for layer in (*self.hidden, self.out):
                assert isinstance(layer, nn.Linear)
                bound = 1.0 / np.sqrt(layer.in_features)
                for p in (layer.weight, layer.bias):
                    p.copy_((torch.rand(p.shape, generator=generator, dtype=p.dtype) * 2.0 - 1.0) * bound)


@dataclass
class FeedForwardNet:
    """The feed-forward network baseline over ``s_{t+1}`` given ``(s_t, a_t)``. A
    :class:`jenga_core.models.protocol.DynamicsModel`; concepts are ignored."""

    config: FeedForwardConfig = field(default_factory=FeedForwardConfig)
    uses_concepts: bool = field(default=False, init=False)
    diagnostics: FitDiagnostics | None = None
    _scaling: _Scaling | None = None
    _net: SkipMLP | None = None
    on_epoch: Callable[[int, int], None] | None = field(default=None, repr=False, compare=False)
    """Told ``(epoch, max_epochs)`` after each epoch of :meth:`fit` (progress); an exception it
    raises stops the fit."""

    @property
    def net(self) -> SkipMLP:
        """The fitted network (standardised inputs to standardised targets)."""
        if self._net is None:
            raise RuntimeError("FeedForwardNet is not fitted: call fit() or load() first")
        return self._net

    # -- fitting ---------------------------------------------------------------------------

    def fit(self, data: TransitionSet) -> None:
        """Train on ``data`` by Adam with early stopping. Deterministic for a config seed;
        concepts are not needed."""
        if len(data) == 0:
            raise ValueError("FeedForwardNet.fit needs at least one transition, got an empty TransitionSet")
        t0 = time.perf_counter()
        cfg = self.config
        raw = np.concatenate([data.states, data.actions], axis=1)
        target = data.next_states - data.states if cfg.target == "delta" else data.next_states
        x_std = raw.std(axis=0)
        y_std = target.std(axis=0)
        x_mean = raw.mean(axis=0)
        x_scale = np.where(x_std > _MIN_SCALE, x_std, 1.0)
        y_mean = target.mean(axis=0)
        y_scale = np.where(y_std > _MIN_SCALE, y_std, _MIN_SCALE)
        x = torch.from_numpy((raw - x_mean) / x_scale)
        y = torch.from_numpy((target - y_mean) / y_scale)
        generator = torch.Generator().manual_seed(cfg.seed)
        train, held = _split(data.push, cfg.validation_fraction, generator)
        net = SkipMLP(cfg.hidden)
        net.initialise(generator)
        history = _train(
            cfg, net, (x[train], y[train]), (x[held], y[held]), generator=generator, on_epoch=self.on_epoch
        )
        check = held if len(held) else train
        with torch.no_grad():
            residual = (net(x[check]) - y[check]).numpy()
        self._scaling = _Scaling(
            x_mean=x_mean,
            x_scale=x_scale,
            y_mean=y_mean,
            y_scale=y_scale,
            residual=np.maximum(np.sqrt(np.mean(residual**2, axis=0)), _MIN_RESIDUAL),
        )
        self._net = net
        self.diagnostics = FitDiagnostics(
            train_loss=history[0],
            validation_loss=history[1],
            best_epoch=int(history[2]),
            seconds=time.perf_counter() - t0,
            rows=len(data),
            validation_rows=len(held),
        )

    # -- prediction ------------------------------------------------------------------------

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        """Predictive distribution of ``s_{t+1}``: ``states`` (n, 9), ``actions`` (n, 3);
        ``concepts`` is ignored. Mean (n, 9) the network's output and std (n, 9) the held-out
        residual std, SI units, push frame."""
        if self._net is None or self._scaling is None:
            raise RuntimeError("FeedForwardNet is not fitted: call fit() or load() first")
        states, actions = _check_inputs(states, actions)
        sc = self._scaling
        x = torch.from_numpy((np.concatenate([states, actions], axis=1) - sc.x_mean) / sc.x_scale)
        with torch.no_grad():
            out = self._net(x).numpy()
        mean = sc.y_mean + sc.y_scale * out
        if self.config.target == "delta":
            mean = mean + states
        std = np.broadcast_to(sc.y_scale * sc.residual, mean.shape).copy()
        return StatePrediction(mean=np.asarray(mean), std=std)

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        """Draws of ``s_{t+1}`` (n_samples, n, 9) from the Gaussian of :meth:`predict`."""
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        return self.predict(states, actions, concepts).sample(rng, n_samples)

    # -- files -----------------------------------------------------------------------------

    def save(self, path: Path) -> None:
        """Write the fitted model to one ``.npz`` file: the layers' weights and biases as arrays
        (``hidden_{i}_weight`` (out, in), ``hidden_{i}_bias``, ``out_weight``, ``out_bias``) and a
        JSON ``metadata`` entry (format version, model kind, config, field names,
        standardisation, residual std). No pickle."""
        if self._net is None or self._scaling is None:
            raise RuntimeError("FeedForwardNet is not fitted: nothing to save")
        meta: dict[str, Any] = {
            "config": asdict(self.config),
            "standardisation": {k: v.tolist() for k, v in asdict(self._scaling).items()},
        }
        arrays = {_array_name(k): v.detach().numpy().copy() for k, v in self._net.state_dict().items()}
        if self.diagnostics is not None:
            d = self.diagnostics
            meta["fit"] = {
                "seconds": d.seconds,
                "rows": d.rows,
                "validation_rows": d.validation_rows,
                "best_epoch": d.best_epoch,
            }
            arrays |= {"train_loss": d.train_loss, "validation_loss": d.validation_loss}
        write_model_file(path, MODEL_KIND, FORMAT_VERSION, meta, arrays)

    @classmethod
    def load(cls, path: Path) -> Self:
        """Read a model written by :meth:`save` and rebuild its network. Raises ValueError on a
        corrupt file, another model's file or another format version."""
        meta, arrays = read_model_file(path, MODEL_KIND, FORMAT_VERSION, "FeedForwardNet")
        try:
            cfg = dict(meta["config"])
            cfg["hidden"] = tuple(int(h) for h in cfg["hidden"])
            config = FeedForwardConfig(**cfg)
            std = meta["standardisation"]
            scaling = _Scaling(
                **{k: np.asarray(std[k], dtype=float) for k in ("x_mean", "x_scale", "y_mean", "y_scale", "residual")}
            )
            net = SkipMLP(config.hidden)
            expected = net.state_dict()
            state = {k: torch.from_numpy(arrays[_array_name(k)].astype(np.float64)) for k in expected}
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: incomplete FeedForwardNet file ({exc!r})") from exc
        _check_shapes(state, expected, scaling, path)
        net.load_state_dict(state)
        net.eval()
        model = cls(config=config)
        model._scaling = scaling
        model._net = net
        fit = meta.get("fit")
        if isinstance(fit, dict):
            nan = np.zeros(0)
            model.diagnostics = FitDiagnostics(
                train_loss=arrays.get("train_loss", nan).astype(float),
                validation_loss=arrays.get("validation_loss", nan).astype(float),
                best_epoch=int(fit.get("best_epoch", -1)),
                seconds=float(fit.get("seconds", float("nan"))),
                rows=int(fit.get("rows", 0)),
                validation_rows=int(fit.get("validation_rows", 0)),
            )
        return model


# -- helpers of this model ---------------------------------------------------------------------


def _array_name(state_key: str) -> str:
    """``hidden.0.weight`` -> ``hidden_0_weight``: the .npz entry of a state-dict tensor."""
    return state_key.replace(".", "_")


def _check_inputs(states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != BATCH_NDIM or states.shape[1] != STATE_DIM:
        raise ValueError(f"states must have shape (n, {STATE_DIM}), got {states.shape}")
    n = states.shape[0]
    if actions.shape != (n, ACTION_DIM):
        raise ValueError(f"actions must have shape ({n}, {ACTION_DIM}), got {actions.shape}")
    return states, actions


def _check_shapes(
    state: dict[str, torch.Tensor], expected: dict[str, torch.Tensor], scaling: _Scaling, path: Path
) -> None:
    for k, v in state.items():
        want = tuple(expected[k].shape)
        if tuple(v.shape) != want:
            raise ValueError(f"{path}: {_array_name(k)} has shape {tuple(v.shape)}, expected {want}")
        if not torch.isfinite(v).all():
            raise ValueError(f"{path}: non-finite {_array_name(k)}")
    for name, v in asdict(scaling).items():
        if v.shape != ((INPUT_DIM,) if name.startswith("x") else (STATE_DIM,)) or not np.isfinite(v).all():
            raise ValueError(f"{path}: standardisation {name} has shape {v.shape} or non-finite values")
    if not np.all(scaling.residual > 0):
        raise ValueError(f"{path}: non-positive residual std")


def _split(push: np.ndarray, fraction: float, generator: torch.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(training rows, validation rows): a random ``fraction`` of the pushes held out (of the
    rows, when there are fewer than 10 pushes); no validation rows for tiny data."""
    n = len(push)
    if n < _MIN_VALIDATION_ROWS:
        return np.arange(n), np.zeros(0, dtype=np.int64)
    pushes = np.unique(push)
    if len(pushes) >= _MIN_VALIDATION_PUSHES:
        order = torch.randperm(len(pushes), generator=generator).numpy()
        held_pushes = pushes[order[: max(1, round(fraction * len(pushes)))]]
        mask = np.isin(push, held_pushes)
    else:
        order = torch.randperm(n, generator=generator).numpy()
        mask = np.zeros(n, dtype=bool)
        mask[order[: max(1, round(fraction * n))]] = True
    return np.flatnonzero(~mask), np.flatnonzero(mask)


def _train(
    cfg: FeedForwardConfig,
    net: SkipMLP,
    train: tuple[torch.Tensor, torch.Tensor],
    held: tuple[torch.Tensor, torch.Tensor],
    *,
    generator: torch.Generator,
    on_epoch: Callable[[int, int], None] | None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Adam on minibatches of ``train`` (x, y) with early stopping on ``held``; leaves ``net``
    with the best epoch's weights. Returns the per-epoch train and validation losses and the best
    epoch."""
    x, y = train
    xv, yv = held
    optimiser = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate)
    train_loss: list[float] = []
    validation_loss: list[float] = []
    best = (np.inf, 0, {k: v.clone() for k, v in net.state_dict().items()})
    for epoch in range(cfg.max_epochs):
        net.train()
        total = 0.0
        for batch in torch.randperm(len(x), generator=generator).split(cfg.batch_size):
            optimiser.zero_grad()
            loss = torch.mean((net(x[batch]) - y[batch]) ** 2)
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(batch)
        train_loss.append(total / len(x))
        net.eval()
        with torch.no_grad():
            score = float(torch.mean((net(xv) - yv) ** 2)) if len(xv) else train_loss[-1]
        validation_loss.append(score if len(xv) else float("nan"))
        if score < best[0]:
            best = (score, epoch, {k: v.clone() for k, v in net.state_dict().items()})
        if on_epoch is not None:
            on_epoch(epoch + 1, cfg.max_epochs)
        if epoch - best[1] >= cfg.patience:
            break
    net.load_state_dict(best[2])
    net.eval()
    return np.array(train_loss), np.array(validation_loss), best[1]
