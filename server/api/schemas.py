"""The wire format of the REST API, in one place: every request and response body."""

from __future__ import annotations

import datetime as dt
import re
import typing
from typing import Annotated, Any, Literal

from fastapi import Path, Query
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationInfo,
    field_validator,
    model_validator,
)

from jenga_core.game.belief_choice import BeliefChoiceConfig
from jenga_core.game.choice import Choice

MAX_ROW_ID = 2**53 - 1
"""The largest id (and offset) the API takes: within SQLite's 64-bit integers, and exact as a
JSON number in any client (JavaScript's largest safe integer)."""


Flag = Annotated[bool, Strict()]
"""A boolean in a request body: ``true`` or ``false`` only (not 1, 0 or "yes")."""

RowId = Annotated[int, Field(ge=1, le=MAX_ROW_ID)]
"""The id of a run, session, job or artifact in a request body."""
IdPath = Annotated[int, Path(ge=1, le=MAX_ROW_ID)]
"""The id of a run, session, job or artifact in a URL path."""
OffsetQuery = Annotated[int, Query(ge=0, le=MAX_ROW_ID, description="rows to skip")]


def _utc(value: dt.datetime) -> dt.datetime:
    """The database keeps UTC without its zone (SQLite): say it, so the wire has RFC 3339."""
    return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value


Timestamp = Annotated[dt.datetime, AfterValidator(_utc)]
"""A moment, UTC, with its zone on the wire (``2026-12-13T19:45:53.809457Z``)."""


class FieldErrorOut(BaseModel):
    """One field a request failed validation on."""

    loc: list[int | str]
    """Where: ``["body", "towers"]``, ``["query", "limit"]``."""
    msg: str
    type: str
    """The rule it broke (pydantic's error type: ``less_than_equal``, ``json_invalid``, ...)."""


def _int_leaves(annotation: object) -> set[object]:
    """The plain types a field's annotation is made of (``list[int] | None`` -> int, None)."""
    args = typing.get_args(annotation)
    if not args:
        return {annotation}
    out: set[object] = set()
    for arg in args:
        out |= _int_leaves(arg)
    return out


class RequestBody(BaseModel):
    """A request body: unknown fields are refused, and so are ``true`` and ``false`` where a
    number is asked (pydantic alone reads them as 1 and 0; JSON Schema's integers exclude them)."""

    model_config = ConfigDict(extra="forbid")

    @field_validator("*", mode="before")
    @classmethod
    def _numbers_are_not_truth_values(cls, value: object, info: ValidationInfo) -> object:
        field = cls.model_fields.get(info.field_name or "")
        kinds = set() if field is None else _int_leaves(field.annotation)
        if not kinds & {int, float} or bool in kinds:
            return value
        items = value if isinstance(value, list) else [value]
        if any(isinstance(item, bool) for item in items):
            raise ValueError("expected a number, not true or false")
        return value


class ErrorOut(BaseModel):
    """Every error answer (each 4xx, 422 included): what was wrong, in words, and for a failed
    validation the fields it failed on."""

    detail: str
    errors: list[FieldErrorOut] = []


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
    created_at: Timestamp
    started_at: Timestamp | None
    ended_at: Timestamp | None
    params: dict[str, Any]
    error: str | None
    summary: dict[str, float] = Field(default_factory=dict, description="the run's summary metrics")
    result: dict[str, Any] | None = Field(
        default=None, description="what the run found (its result document); in GET /runs/{id} only"
    )


class RunPage(BaseModel):
    """A page of runs, in the order asked for, and how many runs the filters match."""

    runs: list[RunOut]
    limit: int
    offset: int
    total: int = Field(description="runs matching the filters, over all pages")


class RunGroup(BaseModel):
    """Runs sharing one value of a parameter: a summary metric's mean and 95% interval."""

    value: Any
    runs: int
    with_metric: int = Field(description="runs of the group that have the metric")
    mean: float | None
    ci_low: float | None
    ci_high: float | None


class RunGroups(BaseModel):
    by: str
    metric: str
    groups: list[RunGroup]


class PushBeliefsOut(BaseModel):
    """The belief over the concepts after each step of one push (Fig. 5)."""

    push_id: int
    layer: int
    position: int
    end: str
    concepts: list[str]
    steps: list[int]
    probabilities: list[list[float]]


class TowerBeliefOut(BaseModel):
    """A game's belief over its tower after ``pushes`` of its pushes (0: before the first), when
    it chose its blocks by one."""

    tower_id: int
    tower_seed: int
    """The seed the game's tower was built from."""
    pushes: int
    """Pushes of the game before this belief (the k of "after k pushes")."""
    loose: list[float | None]
    """P(loose) of each block by index, layer-major (``3 * layer + position``: left, middle,
    right), null where nothing is believed (the layers above the playable ones)."""
    pushed: list[int] | None = Field(min_length=2, max_length=2)
    """(layer, position) of the game's push number ``pushes``, the last one this belief heard;
    null before the first."""
    pushed_end: str | None
    """How that push ended (``extractable``, ``max_force``, ...)."""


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
    media_type: str = Field(description="the file's type, from its name: image/png, text/csv, ...")
    sha256: str
    trained_on: dict[str, Any]
    created_at: Timestamp


class ReplayOut(BaseModel):
    """A run's rerun recording: the .rrd's URL, and the web viewer opened on it (null when
    the viewers are off)."""

    rrd_url: str
    viewer_url: str | None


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
    slot: list[int] | None = Field(min_length=2, max_length=2)
    """(layer, slot) where it was placed."""
    perturbation: float
    placement_error: float | None


# -- sessions ------------------------------------------------------------------------------
SessionKindName = Literal["sim", "robot"]
SessionStatus = Literal["starting", "idle", "busy", "closed", "failed"]
MAX_SEED = 2**32 - 1


class SessionCreate(RequestBody):
    """A new session: ``sim`` (ground-truth sensing) or ``robot`` (the sensing layer's noise
    model between the rig and the controller), on the tower built from ``seed``."""

    kind: SessionKindName = "sim"
    seed: int = Field(default=0, ge=0, le=MAX_SEED)


class TowerOut(BaseModel):
    seed: int
    layers: int
    blocks: int
    sim_time: float
    """Simulated seconds on this tower so far."""


class SessionOut(BaseModel):
    id: int
    kind: SessionKindName
    seed: int
    status: SessionStatus
    created_at: Timestamp
    job_id: int | None
    """The job the session is running, if any."""
    tower: TowerOut | None
    error: str | None
    viser_url: str | None = Field(
        default=None, description="viser through the lab, its camera framing this session's tower (viewers on)"
    )


class LiveState(BaseModel):
    """What a session is doing now: the pushed block and the belief over concepts, by name."""

    session_id: int
    job_id: int | None
    run_id: int | None
    block: list[int] | None = Field(min_length=2, max_length=2)
    """(layer, position) of the block being pushed."""
    push: int | None
    step: int | None
    belief: dict[str, float] | None
    force: list[float] | None = Field(min_length=2, max_length=2)
    """(f_x, f_y) in the push frame, newtons."""
    displacement_mm: float | None


# -- jobs ----------------------------------------------------------------------------------
JobKind = Literal["exploration", "training", "game", "evaluation"]
"""The kind of run a job records (its run's ``kind``, the same word)."""
JobStatus = Literal["queued", "running", "finished", "failed", "cancelled", "interrupted"]


class ExplorationCreate(RequestBody):
    """Explore ``towers`` new towers from ``seed`` on session ``session_id``."""

    session_id: RowId
    towers: int = Field(default=1, ge=1, le=100)
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    max_pushes: int | None = Field(default=None, ge=1, le=45)
    """Pushes per tower at most (None: every playable block)."""


class TrainingCreate(RequestBody):
    """Train HMA on stored exploration runs (no session needed)."""

    exploration_runs: list[RowId] | None = Field(default=None, max_length=1000)
    """None or empty: every finished exploration run."""
    samples: int | None = Field(default=None, ge=2, le=10_000_000)
    """The first this many samples of those runs (None: all)."""
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    iterations: int | None = Field(default=None, ge=100, le=200_000)
    """ADVI iterations (None: the BNN's default, 10,000)."""


class ChoiceConfigIn(RequestBody):
    """How the belief choice weighs the blocks (``jenga_core.game.belief_choice.BeliefChoiceConfig``)."""

    info_weight: float = Field(default=BeliefChoiceConfig.info_weight, ge=0, allow_inf_nan=False)
    """Weight (per nat) on what a push teaches about the other blocks of its layer."""
    min_loose: float = Field(default=BeliefChoiceConfig.min_loose, ge=0, le=1, allow_inf_nan=False)
    """The P(loose) below which a block is not worth a push: the game ends when no untried block
    reaches it (0: every block is pushed in the end)."""
    fragile_weight: float = Field(default=BeliefChoiceConfig.fragile_weight, ge=0, allow_inf_nan=False)
    """What a push that balances the tower on one line (a layer left on its middle block) costs
    in P(loose)."""
    weigh_risk: bool = BeliefChoiceConfig.weigh_risk
    """Order the blocks by P(loose) (1 - risk) / risk, the risk of a fall the belief learnt for
    the block's load (false: by P(loose) alone)."""


HMA_MODEL = r"^(shipped|[0-9]{1,12})$"
"""The models that choose by a tower belief: the shipped one or a training run's (not the oracle
or the exploration policy, which play in random order)."""


class GamesCreate(RequestBody):
    """Play ``towers`` games from ``seed`` on session ``session_id`` with a trained model."""

    model_config = ConfigDict(
        # stated in the schema too, so a client that follows it is never refused for it
        json_schema_extra={
            "if": {"properties": {"choice": {"const": "belief"}}, "required": ["choice"]},
            "then": {"properties": {"model": {"pattern": HMA_MODEL}}},
        }
    )

    session_id: RowId
    model: str = Field(
        default="shipped",
        pattern=r"^(shipped|oracle|exploration|[0-9]{1,12})$",
        description="shipped, oracle, exploration, or a finished training run's id",
    )
    """``shipped`` or a finished training run's id; or no model, on a sim session: ``oracle`` (perfect
    knowledge of the simulated tower: the reference ceiling) or ``exploration`` (the paper's base
    exploration policy)."""
    towers: int = Field(default=1, ge=1, le=100)
    seed: int = Field(default=1000, ge=0, le=MAX_SEED)
    max_pushes: int | None = Field(default=None, ge=1, le=45)
    inference: Literal["window", "hmm"] = "window"
    expected_max: Flag = True
    """Probe each tower for its movable blocks first (the score's ceiling)."""
    choice: Choice = "random"
    """How each game picks its blocks: the paper's uniform draw (``random``), or by the model's
    belief over the tower (``belief``: its folder's ``tower_belief.json``; an HMA model on a sim
    session); the belief is recorded with the run and colours the live tower."""
    choice_config: ChoiceConfigIn | None = None
    """With ``choice`` belief: how it weighs the blocks (None: the defaults); a random choice
    weighs nothing and leaves it unused."""

    @model_validator(mode="after")
    def _belief_needs_a_model(self) -> GamesCreate:
        if self.choice == "belief" and not re.match(HMA_MODEL, self.model):
            raise ValueError(f"choice 'belief' needs a model (shipped or a training run's id), not {self.model!r}")
        return self


class EvaluationCreate(RequestBody):
    """The learning curve (Fig. 2B) on stored and new data: a preset (``ci`` a few minutes,
    ``full`` hours), optionally fewer methods or attempts."""

    preset: Literal["ci", "full"] = "ci"
    methods: list[Literal["hma", "mixture", "feedforward", "ppo", "belief"]] | None = Field(default=None, min_length=1)
    attempts: int | None = Field(default=None, ge=1, le=100)
    seed: int = Field(default=0, ge=0, le=MAX_SEED)
    workers: int = Field(default=2, ge=1, le=64)


class Progress(BaseModel):
    """How far a job is: ``done`` of ``total`` ``unit``, what it does now, the time left."""

    done: int
    total: int
    unit: str
    phase: str | None = None
    """What the job does now, in words: "tower 2 of 5, push 14", "probing block 12 of 45",
    "BNN: ADVI iteration 3,400 of 10,000"."""
    eta_s: float | None = None
    """Seconds left at the pace so far (None before any unit moved, and once it has ended)."""


class JobOut(BaseModel):
    id: int
    kind: JobKind
    status: JobStatus
    session_id: int | None
    run_id: int | None
    progress: Progress
    params: dict[str, Any]
    created_at: Timestamp
    started_at: Timestamp | None
    ended_at: Timestamp | None
    error: str | None
    result: dict[str, Any] | None
    """What the job found (scores, samples, the model path), once finished."""


class JobEvent(BaseModel):
    """One event of a job's stream (Server-Sent Events: ``id`` is ``seq``, ``event`` is ``type``).

    Types: ``status`` (data: the JobOut), ``progress`` (done, total, unit), ``tower`` (a new
    tower: seed), ``sample`` (push, step, block, force, displacement_mm, perturbation_mm,
    belief by concept name or null), ``push`` (a push ended: push, block, end), ``end``
    (the final JobOut)."""

    seq: int
    type: str
    data: dict[str, Any]


class LabOut(BaseModel):
    """The lab's version, its concepts (the order of every belief) and its viewers' URLs
    (null when that viewer is off)."""

    version: str
    concepts: list[str]
    viser_url: str | None
    rerun_url: str | None
    database: str


class ModelUploadOut(BaseModel):
    """An uploaded HMA model, taken: the training run that now holds it (play it by this id)."""

    run_id: int
    sha256: str
    """Of the zip as uploaded."""
    concepts: list[str]
    """The concepts its clusters name."""
