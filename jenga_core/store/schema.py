"""The trial database's tables, as SQLAlchemy 2 typed ORM models.

Portable SQL only (SQLite by default, PostgreSQL for a bigger lab): the vectors of a sample
are stored as one little-endian float64 blob (``LargeBinary``), so that reading 100,000
samples back as arrays is one ``np.frombuffer``, not millions of Python floats.
Times are UTC; lengths metres, forces newtons (the units of ``jenga_core``).
"""

from __future__ import annotations

import datetime as dt
import enum
from typing import Any

from sqlalchemy import JSON, DateTime, Enum, Float, ForeignKey, Index, Integer, LargeBinary, String, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, dt.datetime: DateTime(timezone=True)}  # noqa: RUF012


class RunKind(enum.StrEnum):
    EXPLORATION = "exploration"
    TRAINING = "training"
    GAME = "game"
    EVALUATION = "evaluation"


class RunStatus(enum.StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    FINISHED = "finished"
    FAILED = "failed"
    CANCELLED = "cancelled"
    INTERRUPTED = "interrupted"


class SessionKind(enum.StrEnum):
    SIM = "sim"
    ROBOT = "robot"


class StepKind(enum.StrEnum):
    """What a metric's step counts (MLflow's step, with its unit named)."""

    SAMPLE = "sample"
    PUSH = "push"
    GAME = "game"
    EPOCH = "epoch"
    ITERATION = "iteration"
    """An optimiser's iteration (ADVI)."""


def _enum(cls: type[enum.Enum]) -> Enum:
    return Enum(cls, native_enum=False, length=16, values_callable=lambda e: [m.value for m in e])


class Experiment(Base):
    __tablename__ = "experiments"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(String(2000), default="")
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)
    runs: Mapped[list[Run]] = relationship(back_populates="experiment")


class Run(Base):
    __tablename__ = "runs"
    __table_args__ = (Index("ix_runs_kind_status_created", "kind", "status", "created_at"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id"), index=True)
    kind: Mapped[RunKind] = mapped_column(_enum(RunKind))
    status: Mapped[RunStatus] = mapped_column(_enum(RunStatus), index=True)
    session: Mapped[SessionKind] = mapped_column(_enum(SessionKind))
    seed: Mapped[int | None] = mapped_column(Integer)
    code_version: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow, index=True)
    started_at: Mapped[dt.datetime | None]
    ended_at: Mapped[dt.datetime | None]
    host: Mapped[str | None] = mapped_column(String(255))
    host_pid: Mapped[int | None] = mapped_column(Integer)
    """The host and process that write the run, so that a later start can tell a dead run."""
    error: Mapped[str | None] = mapped_column(String(4000))
    experiment: Mapped[Experiment] = relationship(back_populates="runs")
    params: Mapped[list[Param]] = relationship(back_populates="run", cascade="all, delete-orphan")


class Param(Base):
    """A run's parameter: written once, never changed (MLflow's semantics)."""

    __tablename__ = "params"
    __table_args__ = (UniqueConstraint("run_id", "key"), Index("ix_params_key_value", "key", "value"))

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    key: Mapped[str] = mapped_column(String(200))
    value: Mapped[str] = mapped_column(String(2000))
    """The value as JSON text, so that filters compare like with like on every database."""
    run: Mapped[Run] = relationship(back_populates="params")


class Tower(Base):
    """A tower as built: its seed and every block's sampled dimensions (metres, kilograms)."""

    __tablename__ = "towers"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    seed: Mapped[int] = mapped_column(Integer)
    spec: Mapped[dict[str, Any]]
    termination: Mapped[str | None] = mapped_column(String(32))


class Push(Base):
    __tablename__ = "pushes"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    tower_id: Mapped[int] = mapped_column(ForeignKey("towers.id"), index=True)
    ordinal: Mapped[int] = mapped_column(Integer)
    """Position of the push in its tower's run, from 0."""
    layer: Mapped[int] = mapped_column(Integer)
    position: Mapped[int] = mapped_column(Integer)
    end: Mapped[str] = mapped_column(String(32))
    displacement: Mapped[float] = mapped_column(Float)
    max_force: Mapped[float] = mapped_column(Float)
    perturbation: Mapped[float] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Sample(Base):
    """One 1 mm step of a push.

    ``data`` holds the sample's vectors as one little-endian float64 blob, in the order of
    ``jenga_core.store.samples.SAMPLE_VECTORS``: ``state`` (9), ``action`` (3), ``next_state``
    (9), ground truth ``block_pose`` (4), ``finger_position`` (3), ``wrist_force`` (3);
    ``observation`` is what a robot session's noisy sensors reported (null in simulation,
    where the robot observes the ground truth).
    """

    __tablename__ = "samples"
    __table_args__ = (Index("ix_samples_run_push_step", "run_id", "push_id", "step"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    push_id: Mapped[int] = mapped_column(ForeignKey("pushes.id"))
    step: Mapped[int] = mapped_column(Integer)
    time: Mapped[float] = mapped_column(Float)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    observation: Mapped[bytes | None] = mapped_column(LargeBinary)


class Extraction(Base):
    __tablename__ = "extractions"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    tower_id: Mapped[int] = mapped_column(ForeignKey("towers.id"))
    push_id: Mapped[int | None] = mapped_column(ForeignKey("pushes.id"))
    layer: Mapped[int] = mapped_column(Integer)
    position: Mapped[int] = mapped_column(Integer)
    end: Mapped[str] = mapped_column(String(32))
    slot_layer: Mapped[int | None] = mapped_column(Integer)
    slot_position: Mapped[int | None] = mapped_column(Integer)
    perturbation: Mapped[float] = mapped_column(Float)
    placement_error: Mapped[float | None] = mapped_column(Float)


class Game(Base):
    __tablename__ = "games"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    tower_id: Mapped[int | None] = mapped_column(ForeignKey("towers.id"))
    consecutive_extractions: Mapped[int] = mapped_column(Integer)
    termination: Mapped[str | None] = mapped_column(String(32))


class Belief(Base):
    """A belief over the concepts at one sample: probabilities as a float64 blob."""

    __tablename__ = "beliefs"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    sample_id: Mapped[int | None] = mapped_column(ForeignKey("samples.id"))
    concepts: Mapped[dict[str, Any]]
    probabilities: Mapped[bytes] = mapped_column(LargeBinary)


class TowerBelief(Base):
    """A game's belief over its tower after ``pushes`` of its pushes (0: before the first):
    P(loose) of each block by index (layer-major, ``3 * layer + position``) as one little-endian
    float64 blob, NaN where nothing is believed (the layers above the playable ones)."""

    __tablename__ = "tower_beliefs"
    __table_args__ = (
        UniqueConstraint("tower_id", "pushes"),
        Index("ix_tower_beliefs_run_tower_pushes", "run_id", "tower_id", "pushes"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    tower_id: Mapped[int] = mapped_column(ForeignKey("towers.id"))
    pushes: Mapped[int] = mapped_column(Integer)
    loose: Mapped[bytes] = mapped_column(LargeBinary)


class ModelArtifact(Base):
    """A trained model's file, its content hash and what it was trained on."""

    __tablename__ = "model_artifacts"

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), index=True)
    kind: Mapped[str] = mapped_column(String(64))
    path: Mapped[str] = mapped_column(String(1000))
    sha256: Mapped[str] = mapped_column(String(64))
    trained_on: Mapped[dict[str, Any]]
    created_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class Metric(Base):
    """Append-only metrics: key, value, step with its kind, time (MLflow's semantics)."""

    __tablename__ = "metrics"
    __table_args__ = (Index("ix_metrics_run_key_step", "run_id", "key", "step"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    key: Mapped[str] = mapped_column(String(200))
    value: Mapped[float] = mapped_column(Float)
    step: Mapped[int] = mapped_column(Integer)
    step_kind: Mapped[StepKind] = mapped_column(_enum(StepKind))
    time: Mapped[dt.datetime] = mapped_column(default=utcnow)


class RunResult(Base):
    """What a run found, as one document (a game series' scores and Table 1 counts, a training's
    concepts and final ELBO, an evaluation's curve): written as the run goes and at its end, so
    it outlasts the process that ran it."""

    __tablename__ = "run_results"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    document: Mapped[dict[str, Any]]
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow)


class RunSummary(Base):
    """A run's summary metrics, one number a key (``score_mean``, ``fraction_of_max``,
    ``samples``, ``pushes``, ``wall_s``, ``elbo``, ...): what the runs table sorts and groups by."""

    __tablename__ = "run_summaries"
    __table_args__ = (Index("ix_run_summaries_key_value", "key", "value"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    key: Mapped[str] = mapped_column(String(200), primary_key=True)
    value: Mapped[float] = mapped_column(Float)


class ParamLeaf(Base):
    """A value inside a run's parameter, at its dotted path (``config.max_pushes`` inside
    ``config``), as JSON text: what a filter into a parameter matches, on an index."""

    __tablename__ = "param_leaves"
    __table_args__ = (Index("ix_param_leaves_path_value", "path", "value"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"), primary_key=True)
    path: Mapped[str] = mapped_column(String(400), primary_key=True)
    value: Mapped[str] = mapped_column(String(2000))
