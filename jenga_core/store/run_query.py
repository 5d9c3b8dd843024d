"""The run-list query: filters, ordering and paging of :meth:`TrialStore.list_runs`.

Parameters are stored as canonical JSON text (:func:`param_text`), so a filter on a
parameter's value is a text comparison the database's index answers; a dotted key reads into
a parameter's JSON value through its leaves (:mod:`jenga_core.store.leaves`).
"""

from __future__ import annotations

import datetime as dt
import json
from collections.abc import Mapping
from typing import Any

from sqlalchemy import Select, and_, func, select

from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError

RUN_SORTS = ("id", "kind", "status", "created_at", "ended_at")
"""Run columns :meth:`TrialStore.list_runs` sorts by (besides ``summary.<key>``)."""
SUMMARY_PREFIX = "summary."


def param_text(value: Any) -> str:
    """A parameter's value as the JSON text it is stored and compared as (keys sorted)."""
    try:
        return json.dumps(value, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise StoreError(f"parameter value {value!r} is not JSON: {exc}") from exc


def run_conditions(
    kind: db.RunKind | None,
    status: db.RunStatus | None,
    params: Mapping[str, Any] | None,
    since: dt.datetime | None,
    until: dt.datetime | None,
) -> list[Any]:
    """WHERE conditions on runs for the filters of :meth:`TrialStore.list_runs` (see there)."""
    conds: list[Any] = []
    if kind is not None:
        conds.append(db.Run.kind == db.RunKind(kind))
    if status is not None:
        conds.append(db.Run.status == db.RunStatus(status))
    if since is not None:
        conds.append(db.Run.created_at >= since)
    if until is not None:
        conds.append(db.Run.created_at < until)
    for key, value in (params or {}).items():
        text = param_text(value)
        if "." in key:  # into a parameter's value: its leaves
            match = select(db.ParamLeaf.run_id).where(db.ParamLeaf.path == key, db.ParamLeaf.value == text)
        else:
            match = select(db.Param.run_id).where(db.Param.key == key, db.Param.value == text)
        conds.append(db.Run.id.in_(match))
    return conds


def ordering(sort: str | None, descending: bool, newest_first: bool) -> list[Any]:
    """ORDER BY clauses of :meth:`TrialStore.list_runs` (see there); runs without the sorted
    value come last, ties by id."""
    if sort is None:
        order = db.Run.created_at.desc() if newest_first else db.Run.created_at.asc()
        return [order, db.Run.id.desc() if newest_first else db.Run.id.asc()]
    if sort.startswith(SUMMARY_PREFIX):
        column: Any = db.RunSummary.value  # joined by page_query
    elif sort in RUN_SORTS:
        column = getattr(db.Run, sort)
    else:
        raise StoreError(f"runs sort by one of {', '.join(RUN_SORTS)} or summary.<key>, got {sort!r}")
    tie = db.Run.id.desc() if descending else db.Run.id.asc()
    return [column.is_(None), column.desc() if descending else column.asc(), tie]


def page_query(
    conds: list[Any], *, sort: str | None, descending: bool, newest_first: bool, limit: int, offset: int
) -> Select[db.Run]:
    """The runs matching ``conds``, ordered (:func:`ordering`) and paged."""
    q = select(db.Run)
    if sort is not None and sort.startswith(SUMMARY_PREFIX):
        # an outer join on the summary's key: one pass over its index, not a lookup a run
        on = and_(db.RunSummary.run_id == db.Run.id, db.RunSummary.key == sort.removeprefix(SUMMARY_PREFIX))
        q = q.outerjoin(db.RunSummary, on)
    if conds:
        q = q.where(and_(*conds))
    q = q.order_by(*ordering(sort, descending, newest_first))
    return q.limit(limit).offset(offset)


def count_query(conds: list[Any]) -> Select[int]:
    """How many runs match ``conds``, over all pages."""
    counted = select(func.count()).select_from(db.Run)
    return counted.where(and_(*conds)) if conds else counted
