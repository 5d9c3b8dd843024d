"""``/api/v1/runs``: the runs of the trial database, filtered, ordered and paged; one run, its
metrics and its artifacts. Endpoints are plain functions: FastAPI runs them in its thread pool,
so database reads never block the event loop."""

from __future__ import annotations

import datetime as dt
import json
import math
import re
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.responses import FileResponse
from pydantic import BeforeValidator, Field

from jenga_core.experiments.summary import mean_ci95
from jenga_core.primitives.records import ACTION_FIELDS, STATE_FIELDS
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError, UnknownRunError
from jenga_core.store.param_filter import parse_param_filter
from server.api.deps import StoreDep
from server.api.routes.viewers import proxied_replay_url
from server.api.schemas import (
    ArtifactOut,
    ErrorOut,
    ExtractionOut,
    IdPath,
    MetricHistory,
    MetricPoint,
    OffsetQuery,
    PushBeliefsOut,
    ReplayOut,
    RunGroup,
    RunGroups,
    RunOut,
    RunPage,
    SamplePage,
    TowerBeliefOut,
)
from server.jobs import RECORDING_KIND

router = APIRouter(prefix="/runs", tags=["runs"])

_NOT_FOUND: dict[int | str, dict[str, Any]] = {404: {"model": ErrorOut, "description": "no such run"}}


def _not_a_number(value: object) -> object:
    if isinstance(value, str) and re.fullmatch(r"\s*[+-]?[0-9.eE+-]+\s*", value):
        raise ValueError("a date-time such as 2026-12-13T19:45:00Z, not a number")
    return value


Moment = Annotated[dt.datetime, BeforeValidator(_not_a_number)]
"""A date-time in RFC 3339 (pydantic alone would also take a bare number as Unix time)."""

ParamFilter = Annotated[str, Field(pattern=r"^[^=]+=", max_length=1000)]
"""``KEY=VALUE``: runs whose parameter KEY equals VALUE (read as JSON, else as a string)."""


RunSort = Annotated[
    str,
    Field(
        pattern=r"^(id|kind|status|created_at|ended_at|summary\.[A-Za-z0-9_./-]{1,190})$",
        description="a run column (id, kind, status, created_at, ended_at) or summary.<key>",
    ),
]
ParamQuery = Annotated[
    list[ParamFilter] | None,
    Query(description="KEY=VALUE (VALUE as JSON, else a string); a dotted KEY reads into a parameter; repeatable"),
]


@router.get("", response_model=RunPage)
def list_runs(
    store: StoreDep,
    *,
    kind: db.RunKind | None = None,
    status: db.RunStatus | None = None,
    param: ParamQuery = None,
    since: Moment | None = None,
    until: Moment | None = None,
    order: Literal["newest", "oldest"] = "newest",
    sort: RunSort | None = None,
    descending: bool = True,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: OffsetQuery = 0,
) -> RunPage:
    """Runs filtered by kind, status, parameter values (``config.max_pushes=8`` reads into a
    parameter) and creation time; newest first by default, or sorted by a column or a summary
    metric (``sort=summary.score_mean``; runs without it last). ``total`` counts every match."""
    params = dict(parse_param_filter(p) for p in param or [])
    filters: dict[str, Any] = {"kind": kind, "status": status, "params": params, "since": since, "until": until}
    try:
        runs, total = store.runs_page(
            **filters, newest_first=order == "newest", sort=sort, descending=descending, limit=limit, offset=offset
        )
    except StoreError as exc:
        raise HTTPException(422, str(exc)) from exc
    return RunPage(runs=[RunOut.model_validate(r) for r in runs], limit=limit, offset=offset, total=total or 0)


@router.get("/summary-keys", response_model=list[str])
def get_summary_keys(store: StoreDep, kind: db.RunKind | None = None) -> list[str]:
    """The summary metrics runs (of ``kind``) have, sorted: the columns the runs table can show
    and sort by (``sort=summary.<key>``)."""
    return store.summary_keys(kind)


@router.get("/groups", response_model=RunGroups)
def group_runs(
    store: StoreDep,
    *,
    by: Annotated[str, Query(min_length=1, max_length=200, description="a parameter (dotted: into it) or seed")],
    metric: Annotated[str, Query(pattern=r"^summary\.[A-Za-z0-9_./-]{1,190}$", description="summary.<key>")],
    kind: db.RunKind | None = None,
    status: db.RunStatus | None = None,
    param: ParamQuery = None,
) -> RunGroups:
    """The matching runs grouped by one parameter's value: per group the runs, and the mean of a
    summary metric with its 95% interval (Student t; none under two runs)."""
    params = dict(parse_param_filter(p) for p in param or [])
    try:
        runs = store.list_runs(kind=kind, status=status, params=params, limit=GROUP_LIMIT)
    except StoreError as exc:
        raise HTTPException(422, str(exc)) from exc
    key = metric.removeprefix("summary.")
    groups: dict[str, tuple[Any, list[float], int]] = {}
    for run in runs:
        value = run.seed if by == "seed" else _lookup(run.params, by)
        label = json.dumps(value, sort_keys=True)
        _, values, n = groups.get(label, (value, [], 0))
        if key in run.summary:
            values.append(run.summary[key])
        groups[label] = (value, values, n + 1)
    out = []
    for value, values, n in sorted(groups.values(), key=lambda g: json.dumps(g[0], sort_keys=True)):
        mean, lo, hi = mean_ci95(values)
        interval = {"ci_low": _finite(lo), "ci_high": _finite(hi)}
        out.append(RunGroup(value=value, runs=n, with_metric=len(values), mean=_finite(mean), **interval))
    return RunGroups(by=by, metric=metric, groups=out)


GROUP_LIMIT = 10_000
"""Runs a grouping reads at most."""


def _lookup(params: dict[str, Any], dotted: str) -> Any:
    """The value at a dotted key: a parameter itself, else into its JSON value; None if absent."""
    if dotted in params:
        return params[dotted]
    head, _, path = dotted.partition(".")
    value: Any = params.get(head)
    for part in path.split(".") if path else []:
        value = value.get(part) if isinstance(value, dict) else None
    return value


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


@router.get("/{run_id}", response_model=RunOut, responses=_NOT_FOUND)
def get_run(store: StoreDep, run_id: IdPath) -> RunOut:
    return RunOut.model_validate(store.get_run(run_id))


@router.get("/{run_id}/metrics", response_model=list[str], responses=_NOT_FOUND)
def get_metric_keys(store: StoreDep, run_id: IdPath) -> list[str]:
    """The keys of the run's metrics, sorted."""
    return store.metric_keys(run_id)


@router.get("/{run_id}/metrics/{key:path}", response_model=MetricHistory, responses=_NOT_FOUND)
def get_metric(store: StoreDep, run_id: IdPath, key: str) -> MetricHistory:
    """A metric's history, in the order it was written (e.g. ``elbo`` of a training run)."""
    points = store.metrics(run_id, key)
    return MetricHistory(run_id=run_id, key=key, points=[MetricPoint(step=s, value=v) for s, v in points])


@router.get("/{run_id}/artifacts", response_model=list[ArtifactOut], responses=_NOT_FOUND)
def get_artifacts(store: StoreDep, run_id: IdPath) -> list[ArtifactOut]:
    arts = store.model_artifacts(run_id)
    return [
        ArtifactOut(
            id=a.id,
            kind=a.kind,
            media_type=_media_type(Path(a.path)),
            sha256=a.sha256,
            trained_on=a.trained_on,
            created_at=a.created_at,
        )
        for a in arts
    ]


def _media_type(path: Path) -> str:
    """What an artifact's file is, from its suffix (the dashboard shows ``image/*`` inline)."""
    media = {".png": "image/png", ".csv": "text/csv", ".json": "application/json", ".rrd": "application/x-rerun"}
    return media.get(path.suffix.lower(), "application/octet-stream")


def _artifact_file(store: StoreDep, run_id: int, pick: Callable[[db.ModelArtifact], bool], missing: str) -> Path:
    """The path of the run's last artifact that ``pick`` accepts, checked against its SHA-256
    (404 with ``missing`` when there is none, 409 when the file changed)."""
    arts = [a for a in store.model_artifacts(run_id) if pick(a)]
    if not arts:
        raise HTTPException(404, missing)
    try:
        return store.verify_artifact(arts[-1])
    except StoreError as exc:
        raise HTTPException(409, str(exc)) from exc


def _recording(store: StoreDep, run_id: int) -> Path:
    missing = f"run {run_id} has no rerun recording (it ran without the viewers)"
    return _artifact_file(store, run_id, lambda a: a.kind == RECORDING_KIND, missing)


@router.get(
    "/{run_id}/recording.rrd",
    response_class=FileResponse,
    responses={**_NOT_FOUND, 200: {"content": {"application/octet-stream": {}}, "description": "the .rrd file"}},
)
def get_recording(store: StoreDep, request: Request, run_id: IdPath) -> FileResponse:
    """The run's rerun recording (``.rrd``), as saved when it ended (checked against its SHA-256)."""
    path = _recording(store, run_id)
    headers = {}
    if request.app.state.rerun_base:  # the web viewer, on its own port, fetches it
        headers["Access-Control-Allow-Origin"] = request.app.state.rerun_base
    return FileResponse(path, media_type="application/octet-stream", filename=f"run-{run_id}.rrd", headers=headers)


@router.get(
    "/{run_id}/artifacts/{artifact_id}",
    response_class=FileResponse,
    responses={**_NOT_FOUND, 200: {"content": {"application/octet-stream": {}}, "description": "the file"}},
)
def get_artifact_file(store: StoreDep, run_id: IdPath, artifact_id: IdPath) -> FileResponse:
    """One of the run's recorded files (a model file, a plot, a CSV), as recorded: its path
    comes from the database, never from the request, and its SHA-256 is checked."""
    missing = f"run {run_id} has no artifact {artifact_id}"
    path = _artifact_file(store, run_id, lambda a: a.id == artifact_id, missing)
    return FileResponse(path, media_type=_media_type(path), filename=path.name)


@router.get("/{run_id}/replay", response_model=ReplayOut, responses=_NOT_FOUND)
def get_replay(store: StoreDep, request: Request, run_id: IdPath) -> ReplayOut:
    """Where to replay the run: its .rrd's URL and the rerun web viewer opened on it."""
    _recording(store, run_id)
    rrd_url = str(request.url_for("get_recording", run_id=run_id))
    base = request.app.state.rerun_base
    # rerun's viewer through the lab's own address (its content security policy, its token)
    return ReplayOut(rrd_url=rrd_url, viewer_url=proxied_replay_url(rrd_url) if base else None)


@router.get("/{run_id}/samples", response_model=SamplePage, responses=_NOT_FOUND)
def get_samples(
    store: StoreDep,
    run_id: IdPath,
    offset: OffsetQuery = 0,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> SamplePage:
    """A page of the run's samples in recorded order (push, step)."""
    a = store.run_samples(run_id, offset=offset, limit=limit)
    return SamplePage(
        run_id=run_id,
        offset=offset,
        limit=limit,
        state_fields=list(STATE_FIELDS),
        action_fields=list(ACTION_FIELDS),
        push_id=a.push_id.tolist(),
        step=a.step.tolist(),
        time=a.time.tolist(),
        state=a.state.tolist(),
        action=a.action.tolist(),
        next_state=a.next_state.tolist(),
    )


@router.get("/{run_id}/extractions", response_model=list[ExtractionOut], responses=_NOT_FOUND)
def get_extractions(store: StoreDep, run_id: IdPath) -> list[ExtractionOut]:
    towers = store.tower_outcomes(run_id)
    return [
        ExtractionOut(
            tower_id=t.tower_id,
            layer=e.layer,
            position=e.position,
            end=e.end.value,
            slot=None if e.slot is None else list(e.slot),
            perturbation=e.perturbation,
            placement_error=None if math.isnan(e.placement_error) else e.placement_error,
        )
        for t in towers
        for e in t.extractions
    ]


@router.get("/{run_id}/dependents", response_model=list[RunOut], responses=_NOT_FOUND)
def get_dependents(store: StoreDep, run_id: IdPath) -> list[RunOut]:
    """The runs that use this one: games that played its model, trainings that learnt from it,
    an evaluation's pools and cells (what deleting it would leave without their source)."""
    store.get_run(run_id)
    return [RunOut.model_validate(store.get_run(i)) for i in store.dependents(run_id)]


@router.get("/{run_id}/beliefs", response_model=list[PushBeliefsOut], responses=_NOT_FOUND)
def get_beliefs(store: StoreDep, run_id: IdPath) -> list[PushBeliefsOut]:
    """The belief over the concepts along each push of the run (the paper's Fig. 5, every push)."""
    return [PushBeliefsOut.model_validate(asdict(b)) for b in store.push_beliefs(run_id)]


@router.get("/{run_id}/tower-beliefs", response_model=list[TowerBeliefOut], responses=_NOT_FOUND)
def get_tower_beliefs(store: StoreDep, run_id: IdPath) -> list[TowerBeliefOut]:
    """The belief over each game's tower (P(loose) of every block) before its first push and
    after each one, by tower and then pushes, for games that chose their blocks by it; an empty
    list for a run without any."""
    return [
        TowerBeliefOut(
            tower_id=b.tower_id,
            tower_seed=b.tower_seed,
            pushes=b.pushes,
            loose=[None if math.isnan(p) else p for p in b.loose],
            pushed=None if b.pushed is None else list(b.pushed),
            pushed_end=b.pushed_end,
        )
        for b in store.tower_beliefs(run_id)
    ]


@router.delete(
    "/{run_id}",
    status_code=204,
    responses={
        **_NOT_FOUND,
        409: {"model": ErrorOut, "description": "the run is still running, or other runs use it (without force)"},
    },
)
def delete_run(
    store: StoreDep,
    run_id: IdPath,
    force: Annotated[bool, Query(description="delete it even if other runs use it")] = False,
) -> Response:
    """Delete a finished, failed, cancelled or interrupted run and all it recorded. A run other
    runs use (a training whose model games played, an exploration a training learnt from)
    answers 409 naming them, unless ``force``."""
    try:
        store.delete_run(run_id, force=force)
    except UnknownRunError as exc:
        raise HTTPException(404, str(exc)) from exc
    except StoreError as exc:
        raise HTTPException(409, str(exc)) from exc
    return Response(status_code=204)
