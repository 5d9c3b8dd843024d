"""What the store reads back of a run: :class:`RunInfo` (the run, its parameters and summary),
:class:`TowerOutcome` (a tower's pushes and extractions) and :class:`PushBeliefs` (the belief
along a push), and the queries that fill them inside a caller's session.

They are frozen records of plain values, so a reader holds them after its session closes.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.store import schema as db
from jenga_core.store.samples import F8


@dataclass(frozen=True)
class TowerOutcome:
    """One tower of a run: its pushes and extractions in order (records without samples), and
    how its run on the tower ended (None while it goes on)."""

    tower_id: int
    pushes: tuple[PushRecord, ...]
    extractions: tuple[ExtractionRecord, ...]
    termination: str | None = None


@dataclass(frozen=True)
class RunInfo:
    id: int
    experiment: str
    kind: db.RunKind
    status: db.RunStatus
    session: db.SessionKind
    seed: int | None
    code_version: str
    created_at: dt.datetime
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    params: dict[str, Any]
    error: str | None
    summary: dict[str, float] = field(default_factory=dict)
    """The run's summary metrics (:mod:`jenga_core.store.summaries`)."""
    result: dict[str, Any] | None = None
    """What the run found (its result document); read by :meth:`TrialStore.get_run` only."""


@dataclass(frozen=True)
class PushBeliefs:
    """The belief over ``concepts`` after each listed ``steps`` of one push:
    ``probabilities`` (len(steps), len(concepts)), rows summing to one."""

    push_id: int
    layer: int
    position: int
    end: str
    concepts: tuple[str, ...]
    steps: list[int]
    probabilities: list[list[float]]


def run_params(s: Session, run_ids: list[int]) -> dict[int, dict[str, Any]]:
    """The parameters of each of ``run_ids`` that has any, decoded from JSON."""
    out: dict[int, dict[str, Any]] = {}
    if not run_ids:
        return out
    for rid, key, value in s.execute(
        select(db.Param.run_id, db.Param.key, db.Param.value).where(db.Param.run_id.in_(run_ids))
    ):
        out.setdefault(rid, {})[key] = json.loads(value)
    return out


def run_summaries(s: Session, run_ids: Sequence[int]) -> dict[int, dict[str, float]]:
    """The summary metrics of each of ``run_ids`` that has any."""
    out: dict[int, dict[str, float]] = {}
    if run_ids:
        q = select(db.RunSummary.run_id, db.RunSummary.key, db.RunSummary.value)
        for run_id, key, value in s.execute(q.where(db.RunSummary.run_id.in_(list(run_ids)))):
            out.setdefault(int(run_id), {})[str(key)] = float(value)
    return out


def run_info(
    s: Session,
    run: db.Run,
    params: dict[str, Any] | None = None,
    names: dict[int, str] | None = None,
    summary: dict[str, float] | None = None,
) -> RunInfo:
    """``run`` as a :class:`RunInfo`; ``params``, experiment ``names`` and ``summary`` already
    read for a page of runs are used instead of a query each."""
    if params is None:
        params = run_params(s, [run.id]).get(run.id, {})
    name = names[run.experiment_id] if names else run.experiment.name
    return RunInfo(
        id=run.id,
        experiment=name,
        kind=run.kind,
        status=run.status,
        session=run.session,
        seed=run.seed,
        code_version=run.code_version,
        created_at=run.created_at,
        started_at=run.started_at,
        ended_at=run.ended_at,
        params=params,
        error=run.error,
        summary=summary if summary is not None else run_summaries(s, [run.id]).get(run.id, {}),
    )


def tower_outcomes(s: Session, run_ids: list[int]) -> list[TowerOutcome]:
    """Every tower of ``run_ids`` with its pushes and extractions in order."""
    out: list[TowerOutcome] = []
    towers = s.execute(
        select(db.Tower.id, db.Tower.termination).where(db.Tower.run_id.in_(run_ids)).order_by(db.Tower.id)
    ).all()
    for tower_id, termination in towers:
        pushes = s.scalars(select(db.Push).where(db.Push.tower_id == tower_id).order_by(db.Push.ordinal))
        extractions = s.scalars(
            select(db.Extraction).where(db.Extraction.tower_id == tower_id).order_by(db.Extraction.id)
        )
        out.append(
            TowerOutcome(
                tower_id=int(tower_id),
                pushes=tuple(
                    PushRecord(p.layer, p.position, PushEnd(p.end), (), p.displacement, p.max_force, p.perturbation)
                    for p in pushes
                ),
                extractions=tuple(
                    ExtractionRecord(
                        e.layer,
                        e.position,
                        ExtractionEnd(e.end),
                        None if e.slot_layer is None else (e.slot_layer, int(e.slot_position or 0)),
                        e.perturbation,
                        math.nan if e.placement_error is None else e.placement_error,
                    )
                    for e in extractions
                ),
                termination=termination,
            )
        )
    return out


def push_beliefs(s: Session, run_id: int) -> list[PushBeliefs]:
    """The beliefs recorded along each push of ``run_id``, pushes in recorded order; pushes
    without beliefs are left out."""
    q = (
        select(db.Push.id, db.Push.layer, db.Push.position, db.Push.end, db.Sample.step, db.Belief)
        .join(db.Sample, db.Sample.id == db.Belief.sample_id)
        .join(db.Push, db.Push.id == db.Sample.push_id)
        .where(db.Belief.run_id == run_id)
        .order_by(db.Push.id, db.Sample.step, db.Belief.id)
    )
    found: dict[int, PushBeliefs] = {}
    for push_id, layer, position, end, step, belief in s.execute(q):
        entry = found.get(push_id)
        if entry is None:
            names = tuple(str(n) for n in belief.concepts.get("names", []))
            entry = found[push_id] = PushBeliefs(push_id, layer, position, end, names, [], [])
        entry.steps.append(int(step))
        entry.probabilities.append(np.frombuffer(belief.probabilities, dtype=F8).tolist())
    return list(found.values())
