"""``/api/v1/runs``: the runs of the trial database, filtered, ordered and paged; one run, its
metrics and its artifacts. Endpoints are plain functions: FastAPI runs them in its thread pool,
so database reads never block the event loop."""

from __future__ import annotations

import datetime as dt
import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query

from jenga_core.store import schema as db
from jenga_core.store.store import UnknownRunError
from server.deps import StoreDep
from server.schemas import ArtifactOut, ErrorOut, MetricHistory, MetricPoint, RunOut, RunPage

router = APIRouter(prefix="/runs", tags=["runs"])

_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"model": ErrorOut, "description": "no such run"}}


def _param(text: str) -> tuple[str, object]:
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise HTTPException(422, f"param must be KEY=VALUE (VALUE as JSON), got {text!r}")
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        return key, raw


@router.get("", response_model=RunPage)
def list_runs(
    store: StoreDep,
    *,
    kind: db.RunKind | None = None,
    status: db.RunStatus | None = None,
    param: Annotated[list[str] | None, Query(description="KEY=VALUE, VALUE as JSON; repeatable")] = None,
    since: dt.datetime | None = None,
    until: dt.datetime | None = None,
    order: Literal["newest", "oldest"] = "newest",
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> RunPage:
    """Runs filtered by kind, status, parameter values and creation time, newest first by default."""
    params = dict(_param(p) for p in param or [])
    runs = store.list_runs(
        kind=kind,
        status=status,
        params=params,
        since=since,
        until=until,
        newest_first=order == "newest",
        limit=limit,
        offset=offset,
    )
    return RunPage(runs=[RunOut.model_validate(r) for r in runs], limit=limit, offset=offset)


@router.get("/{run_id}", response_model=RunOut, responses=_NOT_FOUND)
def get_run(store: StoreDep, run_id: int) -> RunOut:
    try:
        return RunOut.model_validate(store.get_run(run_id))
    except UnknownRunError as exc:
        raise HTTPException(404, str(exc)) from exc


@router.get("/{run_id}/metrics/{key:path}", response_model=MetricHistory, responses=_NOT_FOUND)
def get_metric(store: StoreDep, run_id: int, key: str) -> MetricHistory:
    """A metric's history, in the order it was written (e.g. ``elbo`` of a training run)."""
    try:
        points = store.metrics(run_id, key)
    except UnknownRunError as exc:
        raise HTTPException(404, str(exc)) from exc
    return MetricHistory(run_id=run_id, key=key, points=[MetricPoint(step=s, value=v) for s, v in points])


@router.get("/{run_id}/artifacts", response_model=list[ArtifactOut], responses=_NOT_FOUND)
def get_artifacts(store: StoreDep, run_id: int) -> list[ArtifactOut]:
    try:
        arts = store.model_artifacts(run_id)
    except UnknownRunError as exc:
        raise HTTPException(404, str(exc)) from exc
    return [
        ArtifactOut(id=a.id, kind=a.kind, sha256=a.sha256, trained_on=a.trained_on, created_at=a.created_at)
        for a in arts
    ]
