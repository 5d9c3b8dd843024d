"""A run's summary metrics: the numbers the runs table shows, sorts and groups by.

Two sources, merged: what the database's rows say of any run (:func:`recorded_summaries`:
samples, pushes, games and their mean score, extractions, the last ELBO, the wall time), and the
numbers at the top of its result document (:func:`document_summary`: ``fraction_of_max``,
``score_mean``, ``oracle_max_mean``, ...). The store refreshes a run's summary whenever its
result is written; the migration that added the tables filled them the first way for the runs
already recorded.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import Connection, func, select

from jenga_core.store import schema as db


def recorded_summaries(conn: Connection, run_ids: Sequence[int] | None = None) -> dict[int, dict[str, float]]:
    """Per run (all runs, or ``run_ids``), the summary its rows give."""
    out: dict[int, dict[str, float]] = {}

    def where(table: Any, q: Any) -> Any:
        return q if run_ids is None else q.where(table.run_id.in_(list(run_ids)))

    def add(rows: Any, *keys: str) -> None:
        for run_id, *values in rows:
            for key, value in zip(keys, values, strict=True):
                if value is not None and math.isfinite(float(value)):
                    out.setdefault(int(run_id), {})[key] = float(value)

    pushes = select(db.Push.run_id, func.count(), func.sum(db.Push.n_samples)).group_by(db.Push.run_id)
    add(conn.execute(where(db.Push, pushes)), "pushes", "samples")
    games = select(db.Game.run_id, func.count(), func.avg(db.Game.consecutive_extractions)).group_by(db.Game.run_id)
    add(conn.execute(where(db.Game, games)), "games", "score_mean")
    extractions = select(db.Extraction.run_id, func.count()).group_by(db.Extraction.run_id)
    add(conn.execute(where(db.Extraction, extractions)), "extractions")
    last = (
        select(db.Metric.run_id, func.max(db.Metric.id).label("last"))
        .where(db.Metric.key == "elbo")
        .group_by(db.Metric.run_id)
        .subquery()
    )
    add(conn.execute(select(db.Metric.run_id, db.Metric.value).join(last, db.Metric.id == last.c.last)).all(), "elbo")
    if run_ids is not None:
        wanted = set(run_ids)
        out = {k: v for k, v in out.items() if k in wanted}
    times = select(db.Run.id, db.Run.started_at, db.Run.ended_at).where(db.Run.ended_at.is_not(None))
    if run_ids is not None:
        times = times.where(db.Run.id.in_(list(run_ids)))
    for run_id, started, ended in conn.execute(times):
        if started is not None and ended is not None:
            out.setdefault(int(run_id), {})["wall_s"] = (_utc(ended) - _utc(started)).total_seconds()
    return out


def document_summary(document: Mapping[str, Any]) -> dict[str, float]:
    """The finite numbers at the top of a result document (booleans and nested values left out)."""
    return {
        str(k): float(v)
        for k, v in document.items()
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))
    }


def _utc(moment: dt.datetime) -> dt.datetime:
    """SQLite gives naive date-times back: they are UTC, as written."""
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=dt.UTC)
