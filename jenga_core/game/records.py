"""Typed records of runs on towers, and their file format.

A run file is gzip-compressed JSON (``.json.gz``): the tower spec (seed and every block's
dimensions, enough to rebuild it exactly), every push with its samples as arrays, every
extraction, and the run's summary. The trial database (``jenga_core.store``) is where runs
are kept; a run file is an optional, self-contained copy (``jenga explore --out``).
"""

from __future__ import annotations

import gzip
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jenga_core.game.termination import Termination
from jenga_core.primitives.records import (
    ExtractionEnd,
    ExtractionRecord,
    PushEnd,
    PushRecord,
    Sample,
)
from jenga_core.sim.blocks import BlockSpec, BlockSpread, Spread, TowerConfig, TowerSpec

FORMAT_VERSION = 1
_SAMPLE_ARRAYS = ("state", "action", "next_state", "block_pose", "finger_position", "wrist_force")


@dataclass(frozen=True)
class TowerRun:
    """One tower's run: its spec, pushes and extractions in order, and how it ended.

    ``sim_time`` is simulated seconds, ``wall_time`` seconds it took to compute.
    """

    spec: TowerSpec
    pushes: tuple[PushRecord, ...]
    extractions: tuple[ExtractionRecord, ...]
    termination: Termination
    sim_time: float
    wall_time: float

    @property
    def n_samples(self) -> int:
        return sum(len(p.samples) for p in self.pushes)


@dataclass(frozen=True)
class RunSummary:
    """Figures of a run over all its towers."""

    towers: int
    pushes: int
    samples: int
    extractions_tried: int
    extractions_placed: int
    terminations: dict[str, int]
    push_ends: dict[str, int]
    movable_fraction: float
    """Fraction of pushes that moved their block at least 15 mm."""
    sim_time: float
    wall_time: float
    samples_per_second: float


def summarize(runs: list[TowerRun], movable_displacement: float = 0.015) -> RunSummary:
    pushes = [p for r in runs for p in r.pushes]
    ext = [e for r in runs for e in r.extractions]
    wall = sum(r.wall_time for r in runs)
    samples = sum(r.n_samples for r in runs)
    terms: dict[str, int] = {}
    for r in runs:
        terms[r.termination.value] = terms.get(r.termination.value, 0) + 1
    ends: dict[str, int] = {}
    for p in pushes:
        ends[p.end.value] = ends.get(p.end.value, 0) + 1
    moved = [p.displacement >= movable_displacement for p in pushes if p.end != PushEnd.NO_ACCESS]
    return RunSummary(
        towers=len(runs),
        pushes=len(pushes),
        samples=samples,
        extractions_tried=len(ext),
        extractions_placed=sum(e.end == ExtractionEnd.PLACED for e in ext),
        terminations=terms,
        push_ends=ends,
        movable_fraction=float(np.mean(moved)) if moved else float("nan"),
        sim_time=sum(r.sim_time for r in runs),
        wall_time=wall,
        samples_per_second=samples / wall if wall > 0 else float("nan"),
    )


def _spec_to_dict(spec: TowerSpec) -> dict[str, Any]:
    return {"seed": spec.seed, "config": asdict(spec.config), "blocks": [asdict(b) for b in spec.blocks]}


def _spec_from_dict(d: dict[str, Any]) -> TowerSpec:
    c = d["config"]
    spread = BlockSpread(**{k: Spread(**v) for k, v in c["spread"].items()})
    config = TowerConfig(
        layers=c["layers"],
        untouchable_top_layers=c["untouchable_top_layers"],
        side_gap=c["side_gap"],
        spread=spread,
    )
    return TowerSpec(seed=d["seed"], blocks=tuple(BlockSpec(**b) for b in d["blocks"]), config=config)


def _push_to_dict(p: PushRecord) -> dict[str, Any]:
    out: dict[str, Any] = {
        "layer": p.layer,
        "position": p.position,
        "end": p.end.value,
        "displacement": p.displacement,
        "max_force": p.max_force,
        "perturbation": p.perturbation,
        "wall_time": p.wall_time,
        "step": [s.step for s in p.samples],
        "time": [s.time for s in p.samples],
    }
    for name in _SAMPLE_ARRAYS:
        out[name] = [getattr(s, name).tolist() for s in p.samples]
    return out


def _push_from_dict(d: dict[str, Any]) -> PushRecord:
    n = len(d["step"])
    arrays = {name: np.asarray(d[name], dtype=float) for name in _SAMPLE_ARRAYS}
    samples = tuple(
        Sample(
            step=int(d["step"][i]),
            time=float(d["time"][i]),
            **{name: arrays[name][i] for name in _SAMPLE_ARRAYS},
        )
        for i in range(n)
    )
    return PushRecord(
        layer=d["layer"],
        position=d["position"],
        end=PushEnd(d["end"]),
        samples=samples,
        displacement=d["displacement"],
        max_force=d["max_force"],
        perturbation=d["perturbation"],
        wall_time=d["wall_time"],
    )


def _extraction_from_dict(d: dict[str, Any]) -> ExtractionRecord:
    slot = d["slot"]
    return ExtractionRecord(
        layer=d["layer"],
        position=d["position"],
        end=ExtractionEnd(d["end"]),
        slot=None if slot is None else (int(slot[0]), int(slot[1])),
        perturbation=d["perturbation"],
        placement_error=d["placement_error"],
        wall_time=d["wall_time"],
    )


def tower_run_to_dict(run: TowerRun) -> dict[str, Any]:
    return {
        "spec": _spec_to_dict(run.spec),
        "pushes": [_push_to_dict(p) for p in run.pushes],
        "extractions": [asdict(e) | {"end": e.end.value} for e in run.extractions],
        "termination": run.termination.value,
        "sim_time": run.sim_time,
        "wall_time": run.wall_time,
    }


def tower_run_from_dict(d: dict[str, Any]) -> TowerRun:
    return TowerRun(
        spec=_spec_from_dict(d["spec"]),
        pushes=tuple(_push_from_dict(p) for p in d["pushes"]),
        extractions=tuple(_extraction_from_dict(e) for e in d["extractions"]),
        termination=Termination(d["termination"]),
        sim_time=d["sim_time"],
        wall_time=d["wall_time"],
    )


def save_runs(path: Path, runs: list[TowerRun], meta: dict[str, Any] | None = None) -> None:
    """Write ``runs`` to ``path`` (gzip JSON), atomically: a crash leaves no half file."""
    doc = {"format": FORMAT_VERSION, "meta": meta or {}, "towers": [tower_run_to_dict(r) for r in runs]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with gzip.open(tmp, "wt", encoding="utf-8") as fh:
        json.dump(doc, fh)
    tmp.replace(path)


def load_runs(path: Path) -> tuple[list[TowerRun], dict[str, Any]]:
    """Read a run file written by :func:`save_runs`: the towers' runs and the metadata."""
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        doc = json.load(fh)
    if doc.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path}: unknown run file format {doc.get('format')!r}, expected {FORMAT_VERSION}")
    return [tower_run_from_dict(t) for t in doc["towers"]], doc["meta"]
