"""The wire format of the REST API, in one place: every request and response body."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, ConfigDict


class ErrorOut(BaseModel):
    """Every 4xx answer: what was wrong."""

    detail: str


class RunOut(BaseModel):
    """One run of the trial database (an exploration, a training, a game series, ...)."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    experiment: str
    kind: str
    status: str
    session: str
    seed: int | None
    code_version: str
    created_at: dt.datetime
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    params: dict[str, Any]
    error: str | None


class RunPage(BaseModel):
    """A page of runs, in the order asked for."""

    runs: list[RunOut]
    limit: int
    offset: int


class MetricPoint(BaseModel):
    step: int
    value: float


class MetricHistory(BaseModel):
    run_id: int
    key: str
    points: list[MetricPoint]


class ArtifactOut(BaseModel):
    """A trained model's file as recorded (its path on the server is not exposed)."""

    id: int
    kind: str
    sha256: str
    trained_on: dict[str, Any]
    created_at: dt.datetime


class SamplePage(BaseModel):
    """A page of a run's samples as columns; ``state``/``next_state`` rows follow
    ``state_fields``, ``action`` rows ``action_fields`` (SI units, push frame)."""

    run_id: int
    offset: int
    limit: int
    state_fields: list[str]
    action_fields: list[str]
    push_id: list[int]
    step: list[int]
    time: list[float]
    state: list[list[float]]
    action: list[list[float]]
    next_state: list[list[float]]


class ExtractionOut(BaseModel):
    """One extract/place of a run, in order: the block, how it ended, where it went."""

    tower_id: int
    layer: int
    position: int
    end: str
    slot: tuple[int, int] | None
    perturbation: float
    placement_error: float | None
