"""Checks of the physics a dynamics model has learned, after the paper's Fig. 4.

- :func:`friction_cone` (Fig. 4A): for in-contact samples, the model's predicted fingertip force
  ``(f_x normal, f_y tangential)`` of ``s_{t+1}`` given the measured ``s_t`` should lie in the
  Coulomb friction cone ``|f_y| <= mu * f_x`` (``mu = 0.42``, PLA on wood), up to a tolerance
  of the force sensor's noise.
- :func:`resistance_height` (Fig. 4B): the predicted resistive (normal) force ``f_x`` of moving
  blocks against the block's height ``q_z``: a least-squares slope and a rank correlation, for
  the model and for the measured data.

Each check returns its figures (a frozen dataclass); :func:`plot_friction_cone` and
:func:`plot_resistance_height` also write a PNG (matplotlib, Agg, no display).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.concepts.plot import CONCEPT_COLOURS
from jenga_core.files import atomic_path
from jenga_core.models.protocol import DynamicsModel
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import StateIndex

MOVING: tuple[Concept, ...] = (Concept.EASY_MOVE, Concept.HARD_MOVE)
"""The concepts of a block that moves."""
_MIN_RANK_POINTS = 3
"""Fewest points a rank correlation is computed from, a count."""
_MIN_SLOPE_POINTS = 2
"""Fewest points a slope is fitted to, a count."""


@dataclass(frozen=True)
class FrictionConeConfig:
    """``mu``: Coulomb friction coefficient finger/block (PLA on wood 0.35 to 0.5, the paper uses
    0.42); ``tolerance`` (newtons): a force counts as inside if ``|f_y| <= mu * f_x + tolerance``
    (one sensor noise sd, 0.05 N)."""

    mu: float = 0.42
    tolerance: float = 0.05


@dataclass(frozen=True)
class FrictionConeFigures:
    """``rows`` in-contact samples (concept not ``NO_BLOCK``); ``inside`` the fraction of the
    model's predicted (mean) forces inside the cone; ``measured_inside`` the same for the
    recorded ``s_{t+1}``; ``per_concept`` (concept label, rows, inside fraction)."""

    rows: int
    inside: float
    measured_inside: float
    mu: float
    tolerance: float
    per_concept: tuple[tuple[str, int, float], ...]


@dataclass(frozen=True)
class ResistanceFigures:
    """Resistive force ``f_x`` (newtons) of the moving samples (concepts easy/hard move) against
    height ``q_z`` (metres): ``slope`` (N/m) and ``rank_correlation`` (Spearman) of the model's
    predicted mean ``f_x`` of ``s_{t+1}``, ``measured_*`` the same for the recorded ``s_{t+1}``;
    ``layers`` and the mean predicted / measured ``f_x`` per layer."""

    rows: int
    slope: float
    rank_correlation: float
    measured_slope: float
    measured_rank_correlation: float
    layers: tuple[int, ...]
    predicted_per_layer: tuple[float, ...]
    measured_per_layer: tuple[float, ...]


def _inside(fx: np.ndarray, fy: np.ndarray, config: FrictionConeConfig) -> np.ndarray:
    return np.asarray(np.abs(fy) <= config.mu * fx + config.tolerance)


def _require_labelled(data: TransitionSet) -> None:
    if not data.labelled:
        raise ValueError("physics checks need concept-labelled transitions")


def _predicted(model: DynamicsModel, data: TransitionSet) -> np.ndarray:
    concepts = data.concepts if model.uses_concepts else None
    return np.asarray(model.predict(data.states, data.actions, concepts).mean)


def _contact(data: TransitionSet) -> TransitionSet:
    _require_labelled(data)
    rows = data.take(data.concepts != Concept.NO_BLOCK)
    if len(rows) == 0:
        raise ValueError("no in-contact samples (every sample is 'no block')")
    return rows


def friction_cone(
    model: DynamicsModel, data: TransitionSet, config: FrictionConeConfig | None = None
) -> FrictionConeFigures:
    """The fraction of predicted in-contact forces inside the friction cone (Fig. 4A)."""
    cfg = config or FrictionConeConfig()
    rows = _contact(data)
    pred = _predicted(model, rows)
    inside = _inside(pred[:, StateIndex.F_X], pred[:, StateIndex.F_Y], cfg)
    measured = _inside(rows.next_states[:, StateIndex.F_X], rows.next_states[:, StateIndex.F_Y], cfg)
    per_concept = tuple(
        (c.label, int(np.sum(rows.concepts == c)), float(np.mean(inside[rows.concepts == c])))
        for c in Concept
        if np.any(rows.concepts == c)
    )
    return FrictionConeFigures(
        rows=len(rows),
        inside=float(np.mean(inside)),
        measured_inside=float(np.mean(measured)),
        mu=cfg.mu,
        tolerance=cfg.tolerance,
        per_concept=per_concept,
    )


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 of ``x``, ties sharing their mean rank."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    _, inverse = np.unique(x, return_inverse=True)
    return np.asarray(np.bincount(inverse, weights=ranks)[inverse] / np.bincount(inverse)[inverse])


def _rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (NaN if either is constant or there are fewer than 3 points)."""
    if len(x) < _MIN_RANK_POINTS or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(np.corrcoef(_ranks(x), _ranks(y))[0, 1])


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    if len(x) < _MIN_SLOPE_POINTS or np.ptp(x) == 0:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def resistance_height(model: DynamicsModel, data: TransitionSet) -> ResistanceFigures:
    """The resistive force of moving blocks against height, predicted and measured (Fig. 4B)."""
    _require_labelled(data)
    rows = data.take(np.isin(data.concepts, [int(c) for c in MOVING]))
    if len(rows) == 0:
        raise ValueError("no moving samples (concepts easy move / hard move)")
    fx = _predicted(model, rows)[:, StateIndex.F_X]
    measured = rows.next_states[:, StateIndex.F_X]
    qz = rows.states[:, StateIndex.Q_Z]
    layers = np.unique(rows.layer)
    return ResistanceFigures(
        rows=len(rows),
        slope=_slope(qz, fx),
        rank_correlation=_rank_correlation(qz, fx),
        measured_slope=_slope(qz, measured),
        measured_rank_correlation=_rank_correlation(qz, measured),
        layers=tuple(int(layer) for layer in layers),
        predicted_per_layer=tuple(float(fx[rows.layer == layer].mean()) for layer in layers),
        measured_per_layer=tuple(float(measured[rows.layer == layer].mean()) for layer in layers),
    )


def plot_friction_cone(
    model: DynamicsModel, data: TransitionSet, path: Path, config: FrictionConeConfig | None = None
) -> FrictionConeFigures:
    """Write Fig. 4A as a PNG at ``path``: predicted ``(f_y, f_x)`` of in-contact samples by
    concept, the measured forces in grey, and the cone. Returns the figures."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415 - plotting is optional
    from matplotlib.figure import Figure  # noqa: PLC0415

    cfg = config or FrictionConeConfig()
    figures = friction_cone(model, data, cfg)
    rows = _contact(data)
    pred = _predicted(model, rows)
    fig = Figure(figsize=(5.5, 5.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.scatter(rows.next_states[:, StateIndex.F_Y], rows.next_states[:, StateIndex.F_X], s=4, c="0.8", label="measured")
    for c in Concept:
        mask = rows.concepts == c
        if np.any(mask):
            ax.scatter(
                pred[mask, StateIndex.F_Y],
                pred[mask, StateIndex.F_X],
                s=6,
                color=CONCEPT_COLOURS[c],
                label=f"predicted, {c.label}",
            )
    top = max(float(np.max(pred[:, StateIndex.F_X])), float(np.max(rows.next_states[:, StateIndex.F_X])), 0.1)
    fx = np.array([0.0, top])
    ax.plot(cfg.mu * fx, fx, "k-", lw=1)
    ax.plot(-cfg.mu * fx, fx, "k-", lw=1, label=f"cone, mu = {cfg.mu}")
    ax.set_xlabel("tangential force f_y (N)")
    ax.set_ylabel("normal force f_x (N)")
    ax.set_title(f"friction cone: {figures.inside:.0%} predicted inside (+{cfg.tolerance} N)")
    ax.legend(fontsize=7)
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp)
    return figures


def plot_resistance_height(model: DynamicsModel, data: TransitionSet, path: Path) -> ResistanceFigures:
    """Write Fig. 4B as a PNG at ``path``: mean predicted and measured ``f_x`` of moving samples
    per layer. Returns the figures."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415 - plotting is optional
    from matplotlib.figure import Figure  # noqa: PLC0415

    figures = resistance_height(model, data)
    fig = Figure(figsize=(5.5, 4.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(figures.layers, figures.measured_per_layer, "o-", c="0.6", label="measured")
    ax.plot(figures.layers, figures.predicted_per_layer, "o-", label="predicted")
    ax.set_xlabel("layer (0 = bottom)")
    ax.set_ylabel("resistive force f_x of moving blocks (N)")
    ax.set_title(
        f"slope {figures.slope:.2f} N/m, rank corr. {figures.rank_correlation:.2f} "
        f"(measured {figures.measured_rank_correlation:.2f})"
    )
    ax.legend(fontsize=8)
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp)
    return figures
