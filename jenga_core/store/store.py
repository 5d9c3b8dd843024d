"""The store API: write runs as they happen, read them back as arrays, frames or Parquet.

One writer path: every write of a :class:`TrialStore` goes through one lock and one short
transaction (:mod:`jenga_core.store.writing`), and SQLite runs in WAL mode with a busy timeout,
so concurrent sessions queue instead of failing. Each push is committed together with its
samples: a crash loses at most the push in flight. Bad input raises :class:`StoreError`
(:mod:`jenga_core.store.errors`) before anything is written. What reads return lives in
:mod:`jenga_core.store.run_info` and :mod:`jenga_core.store.samples`, the run-list query in
:mod:`jenga_core.store.run_query`.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import os
import socket
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import Engine, delete, func, select, update
from sqlalchemy.orm import Session

from jenga_core.primitives.records import BATCH_NDIM, ExtractionRecord, PushRecord
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.cancelled import RunCancelled
from jenga_core.store.engine import checkpoint, current_revision, head_revision, make_engine, upgrade
from jenga_core.store.errors import RunInUseError, StoreError, StoreUnavailable, UnknownRunError
from jenga_core.store.leaves import leaves
from jenga_core.store.results import plain, refresh_summary
from jenga_core.store.run_info import (
    PushBeliefs,
    RunInfo,
    TowerOutcome,
    push_beliefs,
    run_info,
    run_params,
    run_summaries,
    tower_outcomes,
)
from jenga_core.store.run_query import count_query, page_query, param_text, run_conditions
from jenga_core.store.samples import F8, SampleArrays, pack_samples, read_samples, samples_frame, write_parquet
from jenga_core.store.tower_beliefs import TowerBeliefRow, pack_loose, tower_beliefs
from jenga_core.store.writing import PushWriter, WriteLock

PROBABILITY_TOLERANCE = 1e-6
"""How far from one a stored belief's probabilities may sum (absolute, dimensionless)."""

__all__ = [
    "RunInUseError",
    "RunInfo",
    "StoreError",
    "StoreUnavailable",
    "TowerBeliefRow",
    "TrialStore",
    "UnknownRunError",
]
"""What callers import from here: the store, and the errors and records its methods raise and
return (defined in :mod:`jenga_core.store.errors`, :mod:`jenga_core.store.run_info` and
:mod:`jenga_core.store.tower_beliefs`)."""

DEPENDENCY_PARAMS = ("model_run", "exploration_runs", "evaluation_run", "pool_run")
"""Parameters that name the runs a run depends on."""


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class TrialStore:
    """Runs and what they recorded, in one database (see :mod:`jenga_core.store.schema`)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._write = WriteLock()
        self._pushes = PushWriter(engine)

    @classmethod
    def open(cls, url: str, *, recover: bool = True) -> TrialStore:
        """Open the database at ``url``, upgrading a new or old schema first, and (with
        ``recover``) mark runs whose writer is gone as interrupted."""
        engine = make_engine(url)
        if current_revision(engine) != head_revision():
            upgrade(engine)
        store = cls(engine)
        if recover:
            store.recover_interrupted()
        return store

    def close(self) -> None:
        self.engine.dispose()

    # -- runs ---------------------------------------------------------------------------
    def open_run(
        self,
        kind: db.RunKind,
        params: Mapping[str, Any],
        *,
        seed: int | None = None,
        session: db.SessionKind = db.SessionKind.SIM,
        experiment: str = "default",
        code_version: str = "unknown",
    ) -> int:
        """Create a run in status ``running``; returns its id."""
        texts = {str(k): param_text(v) for k, v in params.items()}
        now = db.utcnow()
        with self._write, Session(self.engine) as s, s.begin():
            exp = s.scalar(select(db.Experiment).where(db.Experiment.name == experiment))
            if exp is None:
                exp = db.Experiment(name=experiment)
                s.add(exp)
                s.flush()
            run = db.Run(
                experiment_id=exp.id,
                kind=db.RunKind(kind),
                status=db.RunStatus.RUNNING,
                session=db.SessionKind(session),
                seed=seed,
                code_version=code_version,
                created_at=now,
                started_at=now,
                host=socket.gethostname(),
                host_pid=os.getpid(),
            )
            s.add(run)
            s.flush()
            s.add_all(db.Param(run_id=run.id, key=k, value=v) for k, v in texts.items())
            s.add_all(db.ParamLeaf(run_id=run.id, path=k, value=v) for k, v in leaves(params).items())
            return run.id

    def reopen_run(self, run_id: int) -> None:
        """Set an ``interrupted``, ``failed`` or ``cancelled`` run running again, owned by this
        process, to go on where it stopped (what it committed stays); a finished or running run
        cannot be reopened."""
        with self._write, Session(self.engine) as s, s.begin():
            run = self._require_run(s, run_id)
            ended = (db.RunStatus.INTERRUPTED, db.RunStatus.FAILED, db.RunStatus.CANCELLED)
            if run.status not in ended:
                raise StoreError(
                    f"run {run_id} is {run.status.value}: only an interrupted, failed or cancelled run goes on"
                )
            run.status, run.ended_at, run.error = db.RunStatus.RUNNING, None, None
            run.host, run.host_pid = socket.gethostname(), os.getpid()

    def log_params(self, run_id: int, params: Mapping[str, Any]) -> None:
        """Add parameters; a parameter already written may not change."""
        texts = {str(k): param_text(v) for k, v in params.items()}
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            existing = {p.key: p.value for p in s.scalars(select(db.Param).where(db.Param.run_id == run_id))}
            for key, text in texts.items():
                if key in existing and existing[key] != text:
                    raise StoreError(f"run {run_id}: parameter {key!r} is {existing[key]}, it cannot change to {text}")
            added = {k: params[k] for k in params if str(k) not in existing}
            s.add_all(db.Param(run_id=run_id, key=k, value=texts[k]) for k in map(str, added))
            s.add_all(db.ParamLeaf(run_id=run_id, path=k, value=v) for k, v in leaves(added).items())

    def close_run(self, run_id: int, status: db.RunStatus, error: str | None = None) -> None:
        status = db.RunStatus(status)
        if status in (db.RunStatus.RUNNING, db.RunStatus.QUEUED):
            raise StoreError(f"a run is closed with a final status, not {status.value!r}")
        with self._write, Session(self.engine) as s, s.begin():
            run = self._require_run(s, run_id)
            run.status = status
            run.ended_at = db.utcnow()
            run.error = error
            s.flush()
            kept = s.get(db.RunResult, run_id)
            refresh_summary(s, run_id, None if kept is None else kept.document)
        # folding the log back is housekeeping: a disk too full for it leaves the log (a later
        # checkpoint folds it), the run is closed either way
        with suppress(StoreUnavailable), self._write:
            checkpoint(self.engine)

    @contextmanager
    def closing(self, run_id: int) -> Iterator[int]:
        """Close ``run_id`` when the block ends: ``finished``; ``cancelled`` on a keyboard
        interrupt or a :class:`RunCancelled`; ``failed`` with the error on any other exception.
        The exception propagates."""
        try:
            yield run_id
        except KeyboardInterrupt:
            self._close_after(run_id, db.RunStatus.CANCELLED, "interrupted from the keyboard")
            raise
        except RunCancelled as exc:
            self._close_after(run_id, db.RunStatus.CANCELLED, str(exc) or "cancelled")
            raise
        except Exception as exc:
            self._close_after(run_id, db.RunStatus.FAILED, f"{type(exc).__name__}: {exc}")
            raise
        self.close_run(run_id, db.RunStatus.FINISHED)

    def _close_after(self, run_id: int, status: db.RunStatus, error: str) -> None:
        """Close a run whose block raised; if the database refuses even that, the run stays
        ``running`` (to be marked interrupted when the store is next opened) and the block's
        own exception is the one that propagates."""
        with suppress(StoreUnavailable):
            self.close_run(run_id, status, error)

    def recover_interrupted(self) -> list[int]:
        """Mark ``running`` runs whose writing process on this host is gone as interrupted."""
        host = socket.gethostname()
        with self._write, Session(self.engine) as s, s.begin():
            rows = s.execute(
                select(db.Run.id, db.Run.host, db.Run.host_pid).where(db.Run.status == db.RunStatus.RUNNING)
            ).all()
            dead = [rid for rid, h, pid in rows if h == host and (pid is None or not _process_alive(pid))]
            if dead:
                s.execute(
                    update(db.Run)
                    .where(db.Run.id.in_(dead))
                    .values(status=db.RunStatus.INTERRUPTED, ended_at=db.utcnow())
                )
            return dead

    # -- what a run records ---------------------------------------------------------------
    def add_tower(self, run_id: int, spec: TowerSpec) -> int:
        doc = {"seed": spec.seed, "config": asdict(spec.config), "blocks": [asdict(b) for b in spec.blocks]}
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            tower = db.Tower(run_id=run_id, seed=spec.seed, spec=doc)
            s.add(tower)
            s.flush()
            return tower.id

    def set_tower_termination(self, tower_id: int, termination: str) -> None:
        with self._write, Session(self.engine) as s, s.begin():
            s.execute(update(db.Tower).where(db.Tower.id == tower_id).values(termination=termination))

    def append_push(self, run_id: int, tower_id: int, ordinal: int, record: PushRecord) -> int:
        """Write a push and all its samples in one transaction; returns the push's id."""
        blobs = pack_samples(record)
        for name in ("displacement", "max_force", "perturbation"):
            if not math.isfinite(getattr(record, name)):
                raise StoreError(f"push {name} is not finite: {getattr(record, name)}")
        push_row = {
            "run_id": run_id,
            "tower_id": tower_id,
            "ordinal": ordinal,
            "layer": record.layer,
            "position": record.position,
            "end": record.end.value,
            "displacement": record.displacement,
            "max_force": record.max_force,
            "perturbation": record.perturbation,
            "n_samples": len(blobs),
            "created_at": db.utcnow(),
        }
        with self._write:
            return self._pushes.write(push_row, record, blobs)

    def append_extraction(self, run_id: int, tower_id: int, push_id: int | None, record: ExtractionRecord) -> int:
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id, running=True)
            row = db.Extraction(
                run_id=run_id,
                tower_id=tower_id,
                push_id=push_id,
                layer=record.layer,
                position=record.position,
                end=record.end.value,
                slot_layer=None if record.slot is None else record.slot[0],
                slot_position=None if record.slot is None else record.slot[1],
                perturbation=record.perturbation,
                placement_error=None if math.isnan(record.placement_error) else record.placement_error,
            )
            s.add(row)
            s.flush()
            return row.id

    def log_metric(self, run_id: int, key: str, value: float, step: int, step_kind: db.StepKind) -> None:
        """Append a metric value (metrics are never overwritten)."""
        if not math.isfinite(value):
            raise StoreError(f"metric {key!r} value is not finite: {value}")
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            s.add(db.Metric(run_id=run_id, key=key, value=float(value), step=step, step_kind=db.StepKind(step_kind)))

    def metric_keys(self, run_id: int) -> list[str]:
        """The keys the run logged metrics under, sorted."""
        with Session(self.engine) as s:
            self._require_run(s, run_id)
            keys = s.scalars(select(db.Metric.key).where(db.Metric.run_id == run_id).distinct())
            return sorted(str(k) for k in keys)

    def metrics(self, run_id: int, key: str) -> list[tuple[int, float]]:
        """A metric's history: (step, value) in the order written."""
        with Session(self.engine) as s:
            self._require_run(s, run_id)
            rows = s.execute(
                select(db.Metric.step, db.Metric.value)
                .where(db.Metric.run_id == run_id, db.Metric.key == key)
                .order_by(db.Metric.id)
            ).all()
            return [(int(step), float(value)) for step, value in rows]

    def add_model_artifact(self, run_id: int, kind: str, path: Path, trained_on: Mapping[str, Any]) -> int:
        """Record a trained model's file with its SHA-256 and what it was trained on
        (e.g. ``{"runs": [3, 4], "samples": 1800}``)."""
        if not path.is_file():
            raise StoreError(f"model artifact {path} is not a file")
        digest = _sha256(path)
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            row = db.ModelArtifact(run_id=run_id, kind=kind, path=str(path), sha256=digest, trained_on=dict(trained_on))
            s.add(row)
            s.flush()
            return row.id

    def dependents(self, run_id: int) -> list[int]:
        """The runs that use run ``run_id``: games that played its model (``model_run``),
        trainings that learnt from it (``exploration_runs``), an evaluation's pools and cells
        (``evaluation_run``, ``pool_run``); ascending."""
        refs = select(db.Param.run_id, db.Param.value).where(db.Param.key.in_(DEPENDENCY_PARAMS))
        found = set()
        with Session(self.engine) as s:
            for user, text in s.execute(refs):
                value = json.loads(text)
                if value == run_id or (isinstance(value, list) and run_id in value):
                    found.add(int(user))
        found.discard(run_id)
        return sorted(found)

    def delete_run(self, run_id: int, *, force: bool = False) -> None:
        """Delete a run that is not running, with everything it recorded, in one transaction
        (its model files on disk are left alone). A run other runs use
        (:meth:`dependents`) raises :class:`RunInUseError` unless ``force``."""
        if not force and (users := self.dependents(run_id)):
            raise RunInUseError(run_id, users)
        with self._write, Session(self.engine) as s, s.begin():
            run = self._require_run(s, run_id)
            if run.status in (db.RunStatus.RUNNING, db.RunStatus.QUEUED):
                raise StoreError(f"run {run_id} is {run.status.value}: cancel it before deleting it")
            tables = (db.RunSummary, db.RunResult, db.ParamLeaf, db.Belief, db.Metric, db.ModelArtifact, db.Game)
            for table in (*tables, db.TowerBelief, db.Sample, db.Extraction, db.Push):
                s.execute(delete(table).where(table.run_id == run_id))
            s.execute(delete(db.Tower).where(db.Tower.run_id == run_id))
            s.delete(run)

    def verify_artifact(self, artifact: db.ModelArtifact) -> Path:
        """The artifact's file, after checking it is there and its SHA-256 is the recorded one."""
        path = Path(artifact.path)
        if not path.is_file():
            raise StoreError(f"model artifact {path} of run {artifact.run_id} is missing")
        if _sha256(path) != artifact.sha256:
            raise StoreError(f"model artifact {path} of run {artifact.run_id} changed since it was recorded")
        return path

    def model_artifacts(self, run_id: int) -> list[db.ModelArtifact]:
        with Session(self.engine, expire_on_commit=False) as s:
            self._require_run(s, run_id)
            return list(s.scalars(select(db.ModelArtifact).where(db.ModelArtifact.run_id == run_id)))

    def game_scores(self, run_id: int) -> list[int]:
        """Consecutive extractions of the run's games, in the order they were recorded."""
        with Session(self.engine) as s:
            self._require_run(s, run_id)
            q = select(db.Game.consecutive_extractions).where(db.Game.run_id == run_id).order_by(db.Game.id)
            return [int(v) for v in s.scalars(q)]

    def add_game(self, run_id: int, tower_id: int | None, consecutive_extractions: int, termination: str | None) -> int:
        if consecutive_extractions < 0:
            raise StoreError(f"consecutive extractions cannot be negative, got {consecutive_extractions}")
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            row = db.Game(
                run_id=run_id,
                tower_id=tower_id,
                consecutive_extractions=consecutive_extractions,
                termination=termination,
            )
            s.add(row)
            s.flush()
            return row.id

    def add_belief(
        self, run_id: int, concepts: Sequence[str], probabilities: np.ndarray, sample_id: int | None = None
    ) -> int:
        """A belief over named concepts at one sample; probabilities must sum to one."""
        p = np.asarray(probabilities, dtype=F8)
        if (
            p.shape != (len(concepts),)
            or not np.all(np.isfinite(p))
            or np.any(p < 0)
            or abs(p.sum() - 1) > PROBABILITY_TOLERANCE
        ):
            raise StoreError(
                f"belief over {list(concepts)} must be {len(concepts)} probabilities summing to 1, got {p}"
            )
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            row = db.Belief(
                run_id=run_id, sample_id=sample_id, concepts={"names": list(concepts)}, probabilities=p.tobytes()
            )
            s.add(row)
            s.flush()
            return row.id

    def add_beliefs(
        self, run_id: int, concepts: Sequence[str], probabilities: np.ndarray, sample_ids: Sequence[int]
    ) -> None:
        """Beliefs at many samples in one transaction: ``probabilities`` (n, k) rows summing to one,
        ``sample_ids`` (n,)."""
        p = np.asarray(probabilities, dtype=F8)
        if p.ndim != BATCH_NDIM or p.shape[1] != len(concepts) or len(p) != len(sample_ids):
            raise StoreError(f"beliefs must be ({len(sample_ids)}, {len(concepts)}), got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0) or np.any(np.abs(p.sum(axis=1) - 1) > PROBABILITY_TOLERANCE):
            raise StoreError("every belief must be probabilities summing to 1")
        names = {"names": list(concepts)}
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            s.add_all(
                db.Belief(run_id=run_id, sample_id=int(i), concepts=names, probabilities=row.tobytes())
                for i, row in zip(sample_ids, p, strict=True)
            )

    def add_tower_belief(self, run_id: int, tower_id: int, pushes: int, loose: np.ndarray) -> int:
        """A game's belief over its tower ``tower_id`` after ``pushes`` of its pushes (0: before
        the first): P(loose) by block index, NaN where nothing is believed; once per tower and
        ``pushes``, while the run is running. Returns the row's id."""
        blob = pack_loose(loose)
        if pushes < 0:
            raise StoreError(f"pushes so far cannot be negative, got {pushes}")
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id, running=True)
            tower = s.get(db.Tower, tower_id)
            if tower is None or tower.run_id != run_id:
                raise StoreError(f"run {run_id} has no tower {tower_id}")
            kept = select(db.TowerBelief.id).where(db.TowerBelief.tower_id == tower_id, db.TowerBelief.pushes == pushes)
            if s.scalar(kept) is not None:
                raise StoreError(f"tower {tower_id} already has its belief after {pushes} pushes")
            row = db.TowerBelief(run_id=run_id, tower_id=tower_id, pushes=pushes, loose=blob)
            s.add(row)
            s.flush()
            return row.id

    # -- reading ------------------------------------------------------------------------
    def tower_beliefs(self, run_id: int) -> list[TowerBeliefRow]:
        """The run's tower beliefs (games that chose their blocks by one), by tower and then
        pushes, each with the push it heard last; empty for a run without any."""
        with Session(self.engine) as s:
            self._require_run(s, run_id)
            return tower_beliefs(s, run_id)

    def push_beliefs(self, run_id: int) -> list[PushBeliefs]:
        """The beliefs recorded along each push of the run (the paper's Fig. 5 for every push),
        pushes in recorded order; pushes without beliefs are left out."""
        with Session(self.engine) as s:
            self._require_run(s, run_id)
            return push_beliefs(s, run_id)

    def get_run(self, run_id: int) -> RunInfo:
        """The run, with its summary and its result document."""
        with Session(self.engine) as s:
            info = run_info(s, self._require_run(s, run_id))
            row = s.get(db.RunResult, run_id)
            return replace(info, result=None if row is None else dict(row.document))

    def record_result(self, run_id: int, document: Mapping[str, Any]) -> None:
        """Keep ``document`` as what run ``run_id`` found (replacing what was kept) and refresh
        its summary: the numbers its rows give, and the numbers at the top of ``document``.
        Written as a run goes and at its end, so the result outlasts the lab that ran it."""
        doc = plain(dict(document))
        with self._write, Session(self.engine) as s, s.begin():
            self._require_run(s, run_id)
            row = s.get(db.RunResult, run_id)
            if row is None:
                s.add(db.RunResult(run_id=run_id, document=doc))
            else:
                row.document, row.updated_at = doc, db.utcnow()
            refresh_summary(s, run_id, doc)

    def summary_keys(self, kind: db.RunKind | None = None) -> list[str]:
        """The summary metrics any run (of ``kind``) has, sorted: the columns the runs table offers."""
        q = select(db.RunSummary.key).distinct().order_by(db.RunSummary.key)
        if kind is not None:
            q = q.join(db.Run, db.Run.id == db.RunSummary.run_id).where(db.Run.kind == db.RunKind(kind))
        with Session(self.engine) as s:
            return [str(k) for k in s.scalars(q)]

    def list_runs(
        self,
        *,
        kind: db.RunKind | None = None,
        status: db.RunStatus | None = None,
        params: Mapping[str, Any] | None = None,
        since: dt.datetime | None = None,
        until: dt.datetime | None = None,
        newest_first: bool = True,
        limit: int = 50,
        offset: int = 0,
        sort: str | None = None,
        descending: bool = True,
    ) -> list[RunInfo]:
        """Runs filtered by kind, status, parameter values and creation time, ordered and paged.

        ``params`` maps a key to the value it must equal; a dotted key (``config.max_pushes``)
        reads into a parameter's JSON value. Runs come by creation time (``newest_first``), or
        by ``sort``: a run column (``id``, ``kind``, ``status``, ``created_at``, ``ended_at``) or
        ``summary.<key>`` (runs without that summary last), ``descending`` or not."""
        runs, _ = self.runs_page(
            kind=kind,
            status=status,
            params=params,
            since=since,
            until=until,
            newest_first=newest_first,
            limit=limit,
            offset=offset,
            sort=sort,
            descending=descending,
            count=False,
        )
        return runs

    def runs_page(
        self,
        *,
        kind: db.RunKind | None = None,
        status: db.RunStatus | None = None,
        params: Mapping[str, Any] | None = None,
        since: dt.datetime | None = None,
        until: dt.datetime | None = None,
        newest_first: bool = True,
        limit: int = 50,
        offset: int = 0,
        sort: str | None = None,
        descending: bool = True,
        count: bool = True,
    ) -> tuple[list[RunInfo], int | None]:
        """:meth:`list_runs`, and (with ``count``) how many runs match over all pages."""
        if limit < 1 or offset < 0:
            raise StoreError(f"limit must be >= 1 and offset >= 0, got {limit} and {offset}")
        conds = run_conditions(kind, status, params, since, until)
        q = page_query(conds, sort=sort, descending=descending, newest_first=newest_first, limit=limit, offset=offset)
        with Session(self.engine) as s:
            runs = list(s.scalars(q))
            ids = [r.id for r in runs]
            params_by_run = run_params(s, ids)
            summaries = run_summaries(s, ids)
            names = {int(i): str(n) for i, n in s.execute(select(db.Experiment.id, db.Experiment.name))}
            infos = [run_info(s, r, params_by_run.get(r.id, {}), names, summaries.get(r.id, {})) for r in runs]
        total = None
        if count:
            with Session(self.engine) as s:
                total = int(s.scalar(count_query(conds)) or 0)
        return infos, total

    def count_runs(
        self,
        *,
        kind: db.RunKind | None = None,
        status: db.RunStatus | None = None,
        params: Mapping[str, Any] | None = None,
        since: dt.datetime | None = None,
        until: dt.datetime | None = None,
    ) -> int:
        """How many runs :meth:`list_runs` would page through with these filters."""
        conds = run_conditions(kind, status, params, since, until)
        with Session(self.engine) as s:
            return int(s.scalar(count_query(conds)) or 0)

    def count_samples(self, run_id: int) -> int:
        with Session(self.engine) as s:
            self._require_run(s, run_id)
            return int(s.scalar(select(func.count()).select_from(db.Sample).where(db.Sample.run_id == run_id)) or 0)

    def run_samples(self, run_ids: int | Iterable[int], *, offset: int = 0, limit: int | None = None) -> SampleArrays:
        """The samples of one run or several, as arrays, in write order (run, push, step);
        ``offset`` and ``limit`` page through them."""
        ids = [int(run_ids)] if isinstance(run_ids, int) else [int(r) for r in run_ids]
        if offset < 0 or (limit is not None and limit < 1):
            raise StoreError(f"offset must be >= 0 and limit >= 1, got {offset} and {limit}")
        with Session(self.engine) as s:
            for rid in ids:
                self._require_run(s, rid)
        return read_samples(self.engine, ids, offset, limit)

    def sample_ids(self, push_id: int) -> list[int]:
        """The ids of a push's samples, in step order."""
        with Session(self.engine) as s:
            return [
                int(i)
                for i in s.scalars(select(db.Sample.id).where(db.Sample.push_id == push_id).order_by(db.Sample.step))
            ]

    def tower_outcomes(self, run_ids: int | Iterable[int]) -> list[TowerOutcome]:
        """Every tower of the runs with its pushes and extractions in order (records without
        their samples: ends, blocks, displacements, forces), for counting outcomes (Table 1)."""
        ids = [int(run_ids)] if isinstance(run_ids, int) else [int(r) for r in run_ids]
        with Session(self.engine) as s:
            for rid in ids:
                self._require_run(s, rid)
            return tower_outcomes(s, ids)

    def push_blocks(self, push_ids: Iterable[int]) -> dict[int, tuple[int, int, str]]:
        """The pushed block and ending of each push: ``{push_id: (layer, position, end)}``."""
        ids = [int(p) for p in push_ids]
        out: dict[int, tuple[int, int, str]] = {}
        with Session(self.engine) as s:
            for start in range(0, len(ids), 500):
                rows = s.execute(
                    select(db.Push.id, db.Push.layer, db.Push.position, db.Push.end).where(
                        db.Push.id.in_(ids[start : start + 500])
                    )
                )
                out.update({int(r[0]): (int(r[1]), int(r[2]), str(r[3])) for r in rows})
        missing = sorted(set(ids) - set(out))
        if missing:
            raise UnknownRunError(f"no pushes with ids {missing[:5]}")
        return out

    def training_set(self, run_ids: Iterable[int] | None = None) -> SampleArrays:
        """Samples of many exploration runs: the given ones, or every finished exploration."""
        if run_ids is None:
            with Session(self.engine) as s:
                run_ids = list(
                    s.scalars(
                        select(db.Run.id).where(
                            db.Run.kind == db.RunKind.EXPLORATION, db.Run.status == db.RunStatus.FINISHED
                        )
                    )
                )
        return self.run_samples(list(run_ids))

    def samples_frame(self, run_ids: int | Iterable[int]) -> pd.DataFrame:
        """The samples as a pandas DataFrame with one named column per vector component
        (``s_q_x`` .. ``s_J_y``, ``a_phi`` .., ``s1_q_x`` .., ``block_x`` ..)."""
        return samples_frame(self.run_samples(run_ids))

    def export_parquet(self, run_ids: int | Iterable[int], path: Path) -> Path:
        """Write the samples of the runs to a Parquet file (pandas, polars, DuckDB read it)."""
        return write_parquet(self.samples_frame(run_ids), path)

    # -- helpers ------------------------------------------------------------------------
    def _require_run(self, s: Session, run_id: int, running: bool = False) -> db.Run:
        run = s.get(db.Run, run_id)
        if run is None:
            raise UnknownRunError(f"no run with id {run_id}")
        if running and run.status != db.RunStatus.RUNNING:
            raise StoreError(f"run {run_id} is {run.status.value}; only a running run takes new records")
        return run
