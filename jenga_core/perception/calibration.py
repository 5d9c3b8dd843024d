"""Calibrating perception: which blocks of a calibration tower to push, and per-field summaries of
the errors measured on those pushes (the observation noise the inference assumes from them).

Calibration towers are neither test towers (seeds 1000 and up) nor exploration towers (0 and up):
:data:`CALIBRATION_TOWERS` counts down from 999. On each, :func:`calibration_blocks` picks loose
blocks (no load from the layer above: a push moves them) and stuck ones (the most loaded: a push
barely moves them), spread over the tower's height, so that the errors cover both kinds of push.
The pushing and estimating itself belongs to the robot layer
(``jenga_core.robot.perceived.measure_perception``); this module only chooses and summarises.

Errors are ``estimate - truth`` (n, 9) in :data:`~jenga_core.primitives.records.STATE_FIELDS`
order, SI units (metres, radians, newtons).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from jenga_core.primitives.records import BATCH_NDIM, STATE_DIM, STATE_FIELDS
from jenga_core.sim.blocks import BlockId
from jenga_core.sim.tower import TowerSim

CALIBRATION_TOWERS: tuple[int, ...] = (999, 998, 997)
"""Tower seeds for calibration: below the test towers (1000+), far above exploration's first."""


@dataclass(frozen=True)
class CalibrationConfig:
    """How many blocks of a calibration tower are pushed: ``movable`` loose ones (load under
    ``load_threshold`` newtons) and ``stuck`` loaded ones, from layer ``min_layer`` up."""

    movable: int = 4
    stuck: int = 2
    min_layer: int = 2
    load_threshold: float = 1e-3

    def __post_init__(self) -> None:
        if self.movable < 0 or self.stuck < 0 or self.movable + self.stuck == 0:
            raise ValueError(f"need movable, stuck >= 0 and at least one block, got {self.movable}, {self.stuck}")
        if self.min_layer < 0:
            raise ValueError(f"min_layer must be >= 0, got {self.min_layer}")
        if self.load_threshold <= 0:
            raise ValueError(f"load_threshold must be > 0 newtons, got {self.load_threshold}")


def _spread(blocks: Sequence[BlockId], n: int) -> list[BlockId]:
    """``n`` of ``blocks`` (layer-major) evenly spaced over the list (all of them when fewer)."""
    if n >= len(blocks):
        return list(blocks)
    picks = np.unique(np.round(np.linspace(0, len(blocks) - 1, n)).astype(int))
    return [blocks[i] for i in picks]


def calibration_blocks(sim: TowerSim, config: CalibrationConfig | None = None) -> list[BlockId]:
    """The blocks of the settled tower ``sim`` to push for calibration: ``config.movable`` loose
    blocks, then ``config.stuck`` of the most loaded ones, each group spread over the playable
    layers from ``config.min_layer`` up (layer-major within a group). Fewer when the tower has fewer."""
    config = config or CalibrationConfig()
    loads = sim.block_loads()
    blocks = [b for b in sim.spec.playable_blocks() if b.layer >= config.min_layer]
    loose = [b for b in blocks if loads[b.index] < config.load_threshold]
    loaded = [b for b in blocks if loads[b.index] >= config.load_threshold]
    # The most loaded half of the loaded blocks, spread over the height: stuck, not merely touching.
    most = sorted(loaded, key=lambda b: -loads[b.index])[: max(config.stuck, len(loaded) // 2)]
    stuck = sorted(most, key=lambda b: b.index)
    return _spread(loose, config.movable) + _spread(stuck, config.stuck)


@dataclass(frozen=True, eq=False)
class FieldErrors:
    """Per-field error summary: ``rms`` and ``median_abs`` (9,) STATE_FIELDS order, SI units, over
    ``n`` samples. The RMS is the observation std the inference takes (a bias counts as noise)."""

    rms: np.ndarray
    median_abs: np.ndarray
    n: int


def field_errors(errors: np.ndarray | Sequence[np.ndarray]) -> FieldErrors:
    """Summarise errors (n, 9), or a sequence of such arrays pooled (e.g. one per tower)."""
    e = np.asarray(errors, dtype=float) if isinstance(errors, np.ndarray) else np.concatenate(list(errors), axis=0)
    if e.ndim != BATCH_NDIM or e.shape[1] != STATE_DIM or len(e) == 0:
        raise ValueError(f"errors must have shape (n >= 1, {STATE_DIM}), got {e.shape}")
    if not np.isfinite(e).all():
        raise ValueError("errors must be finite")
    return FieldErrors(np.sqrt(np.mean(e * e, axis=0)), np.median(np.abs(e), axis=0), len(e))


def field_unit(name: str) -> tuple[float, str]:
    """Display scale and unit of a state field: mm for lengths, degrees for q_theta, N for forces."""
    if name not in STATE_FIELDS:
        raise ValueError(f"unknown state field {name!r}; fields are {STATE_FIELDS}")
    if name == "q_theta":
        return float(np.degrees(1.0)), "deg"
    if name.startswith("f_"):
        return 1.0, "N"
    return 1e3, "mm"


def std_table(columns: Mapping[str, FieldErrors]) -> str:
    """A plain-text table, one row a field: RMS and median |error| of each column (display units)."""
    names = list(columns)
    head = f"{'field':8} {'unit':4} " + " ".join(f"{n + ' rms':>16} {n + ' med':>16}" for n in names)
    lines = [head]
    for k, name in enumerate(STATE_FIELDS):
        scale, unit = field_unit(name)
        cells = " ".join(f"{scale * columns[n].rms[k]:16.4g} {scale * columns[n].median_abs[k]:16.4g}" for n in names)
        lines.append(f"{name:8} {unit:4} {cells}")
    lines.append(f"{'samples':13} " + " ".join(f"{columns[n].n:>33d}" for n in names))
    return "\n".join(lines)


def std_tuple(summary: FieldErrors, digits: int = 3) -> tuple[float, ...]:
    """The RMS (9,) as a tuple of floats rounded to ``digits`` significant digits, SI units: the
    form of an observation-noise constant."""
    return tuple(float(f"{s:.{digits}g}") for s in summary.rms)
