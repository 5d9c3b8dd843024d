"""Jobs: an exploration, a training run or a game series, started over REST, run on a
session's worker (or, needing no rig, on the job pool), followed over Server-Sent Events.

A job opens its run in the trial database before the ``POST`` answers (so the answer carries
the run id and a bad request records nothing), then runs it under a :class:`JobMonitor`:
progress, each new tower, each push step (to the session, the live viewers and the job's
event stream). Cancelling sets a flag the experiment checks at every push step: the run closes
as ``cancelled`` with every finished push recorded.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Protocol

from jenga_core.concepts.concept import Concept
from jenga_core.experiments.monitor import StepInfo
from jenga_core.game.records import summarize
from jenga_core.inference.belief import ConceptInference, OnlineBelief
from jenga_core.primitives.records import StateIndex
from jenga_core.sim.tower import TowerSim
from jenga_core.store import schema as db
from jenga_core.store.cancelled import RunCancelled
from jenga_core.store.errors import StoreError
from jenga_core.store.schema import SessionKind
from jenga_core.store.store import TrialStore
from server.live.events import LiveSink, SampleEvent
from server.ops.memory import release_freed_memory
from server.sessions import Session

log = logging.getLogger(__name__)

CONCEPT_NAMES = tuple(c.label for c in Concept)
TERMINAL = ("finished", "failed", "cancelled", "interrupted")
LAB_STOPPED = "the lab stopped"
"""The error of a run that was going when the lab stopped (SIGTERM, Ctrl-C): ``interrupted``."""
PROGRESS_EVERY = 5.0
"""Seconds between two progress documents a job keeps as its run's result while it runs."""
PHASE_FRACTION_STEP = 1e-3
"""The least change of a phase's fraction that goes out again as a progress event."""
RECORDING_KIND = "rerun/recording"
"""The artifact kind of a run's .rrd file."""


class JobError(Exception):
    status = 409


class UnknownJob(JobError, LookupError):  # noqa: N818 - reads as the answer: unknown job
    status = 404


class Experiment(Protocol):
    """What a job runs (``jenga_core.experiments``: Exploration, Training, Games)."""

    def open(self, code_version: str = ..., session: SessionKind = ...) -> int: ...

    def run(self, monitor: Any = ...) -> Any: ...


class Job:
    """One job: its state, progress and a bounded log of events for its stream.

    Events are dicts ``{"seq", "type", "data"}``; ``seq`` counts from 0. The last
    ``max_events`` are kept for late subscribers (``Last-Event-ID`` replays from them).
    """

    def __init__(
        self,
        job_id: int,
        kind: str,
        params: dict[str, Any],
        session_id: int | None,
        max_events: int = 5000,
        *,
        stream_interval: float = 0.0,
    ) -> None:
        if not 0.0 <= stream_interval <= 1.0:
            raise ValueError(f"stream_interval must be 0 to 1 s, got {stream_interval}")
        self.stream_interval = stream_interval
        """Seconds a batch of events waits for more before it goes to the streams (0: at once)."""
        self.id = job_id
        self.kind = kind
        self.params = params
        self.session_id = session_id
        self.status = "queued"
        self.run_id: int | None = None
        self.done = 0
        self.total = 0
        self.unit = ""
        self.phase: str | None = None
        """What the job does now, in words ("tower 2 of 5, push 14")."""
        self.fraction = 0.0
        """The fraction of the current unit done (refines the time-left estimate)."""
        self.created_at = dt.datetime.now(dt.UTC)
        self.started_at: dt.datetime | None = None
        self.ended_at: dt.datetime | None = None
        self.error: str | None = None
        self.result: dict[str, Any] | None = None
        self.samples = 0
        """Push steps streamed so far."""
        self.first_sample = threading.Event()
        self.cancel_requested = threading.Event()
        self.lab_stopping = False
        """Set when the lab stops: the job ends ``interrupted``, not ``cancelled``."""
        self.ended = threading.Event()
        self.future: Future[None] | None = None
        self._events: deque[dict[str, Any]] = deque(maxlen=max_events)
        self._seq = 0
        self.end_seq: int | None = None
        """The ``end`` event's seq, once emitted."""
        self._lock = threading.Lock()
        self._followers = threading.Condition(self._lock)
        """Notified whenever a stream starts or stops following the job."""
        self._subscribers: list[tuple[asyncio.AbstractEventLoop, asyncio.Queue[list[dict[str, Any]]]]] = []
        self._pending: dict[asyncio.AbstractEventLoop, list[dict[str, Any]]] = {}
        """Events emitted but not yet handed to each loop's streams (a flush is scheduled)."""

    @property
    def terminal(self) -> bool:
        return self.status in TERMINAL

    def view(self) -> dict[str, Any]:
        """The job as the API shows it (``schemas.JobOut``)."""
        return {
            "id": self.id,
            "kind": self.kind,
            "status": self.status,
            "session_id": self.session_id,
            "run_id": self.run_id,
            "progress": self.progress(),
            "params": self.params,
            "created_at": self.created_at,
            "started_at": self.started_at,
            "ended_at": self.ended_at,
            "error": self.error,
            "result": self.result,
        }

    def progress(self) -> dict[str, Any]:
        """Units done of the total, the phase in words and the seconds left (``schemas.Progress``)."""
        return {"done": self.done, "total": self.total, "unit": self.unit, "phase": self.phase, "eta_s": self.eta_s()}

    def eta_s(self) -> float | None:
        """Seconds left at the pace so far (None before any work is done, or once it has ended)."""
        if self.terminal or self.started_at is None or self.total <= 0:
            return None
        done = min(1.0, (self.done + min(max(self.fraction, 0.0), 1.0)) / self.total)
        if done <= 0.0:
            return None
        elapsed = (dt.datetime.now(dt.UTC) - self.started_at).total_seconds()
        return max(0.0, elapsed * (1.0 - done) / done)

    # -- the event stream -------------------------------------------------------------
    def emit(self, type_: str, data: dict[str, Any]) -> None:
        """Append an event and hand it to every subscriber's loop (thread-safe).

        Events reach a loop in batches: the first event after a flush schedules one (one wake-up
        of that loop), and the events emitted before it runs join the same batch. So a loop kept
        busy by many streams wakes less often, not once an event per stream, and a stream sends
        a batch as one write. A stream may see an event both in its backlog and in a batch (it
        subscribed in between): streams skip what they have sent (by ``seq``). With a
        ``stream_interval`` a batch also waits that long for more, so a stream writes at most
        1 / stream_interval times a second however fast the job emits."""
        with self._lock:
            seq = self._seq
            event = {"seq": seq, "type": type_, "data": data}
            self._seq += 1
            self._events.append(event)
            if type_ == "end":
                self.end_seq = seq
            wake = []
            for loop in {loop for loop, _ in self._subscribers}:
                pending = self._pending.setdefault(loop, [])
                if not pending or loop.is_closed():  # a closed loop never flushes: find out below
                    wake.append(loop)
                pending.append(event)
        for loop in wake:
            try:
                loop.call_soon_threadsafe(self._flush_soon, loop)
            except RuntimeError:  # that loop is closed: its clients are gone
                with self._lock:
                    self._pending.pop(loop, None)
                    self._subscribers = [(lp, q) for lp, q in self._subscribers if lp is not loop]
                    self._followers.notify_all()

    def _flush_soon(self, loop: asyncio.AbstractEventLoop) -> None:
        """On ``loop``: flush now, or after ``stream_interval`` (the events emitted meanwhile join)."""
        if self.stream_interval > 0:
            loop.call_later(self.stream_interval, self._flush, loop)
        else:
            self._flush(loop)

    def _flush(self, loop: asyncio.AbstractEventLoop) -> None:
        """On ``loop``: hand the events pending for it to each of its streams, as one batch."""
        with self._lock:
            batch = self._pending.pop(loop, [])
            queues = [q for lp, q in self._subscribers if lp is loop]
        if batch:
            for q in queues:
                q.put_nowait(batch)

    def subscribe(
        self, loop: asyncio.AbstractEventLoop, after: int = -1
    ) -> tuple[list[dict[str, Any]], asyncio.Queue[list[dict[str, Any]]], bool]:
        """The kept events with ``seq > after``, a queue that gets every later one in batches
        (lists in ``seq`` order, perhaps repeating some of the backlog), and whether the stream had
        already ended at or before ``after`` (nothing more will come)."""
        q: asyncio.Queue[list[dict[str, Any]]] = asyncio.Queue()
        with self._lock:
            backlog = [e for e in self._events if e["seq"] > after]
            over = self.end_seq is not None and self.end_seq <= after
            if not over:
                self._subscribers.append((loop, q))
                self._followers.notify_all()
        return backlog, q, over

    def unsubscribe(self, q: asyncio.Queue[list[dict[str, Any]]]) -> None:
        with self._lock:
            self._subscribers = [(lp, sq) for lp, sq in self._subscribers if sq is not q]
            self._followers.notify_all()

    def wait_unsubscribed(self, timeout: float) -> bool:
        """Wait until no stream follows the job (each leaves once it has sent the end, or once
        its client is gone); whether that happened within ``timeout`` seconds."""
        with self._lock:
            return self._followers.wait_for(lambda: not self._subscribers, timeout)

    def wait_followed(self, streams: int, timeout: float) -> bool:
        """Wait until at least ``streams`` streams follow the job; whether they did within
        ``timeout`` seconds."""
        with self._lock:
            return self._followers.wait_for(lambda: len(self._subscribers) >= streams, timeout)

    def kept_events(self, after: int, upto: int) -> list[dict[str, Any]]:
        """The kept events with ``after < seq <= upto``."""
        with self._lock:
            return [e for e in self._events if after < e["seq"] <= upto]

    @property
    def last_seq(self) -> int:
        """The last event's seq (-1 before the first): ``after=last_seq`` follows from now on."""
        with self._lock:
            return self._seq - 1

    def compact(self, keep_samples: int = 500) -> None:
        """Drop all but the last ``keep_samples`` sample events (a finished job's stream keeps
        its status, progress and tower events whole, and stays bounded however long it ran)."""
        with self._lock:
            samples = [e for e in self._events if e["type"] == "sample"]
            drop = {id(e) for e in samples[: max(0, len(samples) - keep_samples)]}
            self._events = deque((e for e in self._events if id(e) not in drop), maxlen=self._events.maxlen)

    @property
    def subscribers(self) -> int:
        with self._lock:
            return len(self._subscribers)

    def status_event(self, type_: str = "status") -> None:
        self.emit(type_, _jsonable(self.view()))


def _jsonable(doc: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.isoformat() if isinstance(v, dt.datetime) else v) for k, v in doc.items()}


class JobMonitor:
    """The :class:`~jenga_core.experiments.monitor.Monitor` of a job: progress and steps go to
    the job's stream, the session's live state and the live viewers."""

    def __init__(
        self,
        job: Job,
        sink: LiveSink,
        session: Session | None,
        watcher: ConceptInference | None = None,
        store: TrialStore | None = None,
    ) -> None:
        self.job = job
        self.sink = sink
        self.session = session
        self.store = store
        """Where the job's progress is kept as its run's result while it runs (None: not kept)."""
        self._kept = time.monotonic()
        self.samples = 0
        self.watcher = None if watcher is None else OnlineBelief(watcher)
        """Where the experiment infers nothing (exploration), the belief a model would hold,
        for people watching: it does not steer the push."""

    def opened(self, run_id: int, total: int, unit: str) -> None:
        self.job.total, self.job.unit = total, unit
        self.job.emit("progress", self.job.progress())

    def advanced(self, n: int = 1) -> None:
        self.job.done += n
        self.job.fraction = 0.0
        self.job.emit("progress", self.job.progress())
        now = time.monotonic()
        if self.store is not None and self.job.run_id is not None and now - self._kept >= PROGRESS_EVERY:
            self._kept = now
            progress = self.job.progress()
            try:
                self.store.record_result(self.job.run_id, {"progress": progress, "samples_streamed": self.samples})
            except StoreError:
                log.exception("keeping the progress of run %s", self.job.run_id)

    def phase(self, text: str, fraction: float = 0.0) -> None:
        """A new phase: kept on the job and sent as a progress event (once per change, so a
        phase told at every push step costs one event)."""
        job = self.job
        if text == job.phase and abs(fraction - job.fraction) < PHASE_FRACTION_STEP:
            return
        job.phase, job.fraction = text, fraction
        job.emit("progress", job.progress())

    def watch(self, sim: TowerSim) -> None:
        if self.session is not None:
            self.session.attach(sim)
        self.job.emit("tower", {"seed": sim.spec.seed, "layers": sim.spec.layers})

    def stepped(self, info: StepInfo) -> None:
        run_id = self.job.run_id
        if run_id is None:
            return
        info_source = None if info.belief is None else "controller"
        if info.belief is None and self.watcher is not None:
            info = replace(info, belief=self.watcher.step(info.push, info.state, info.action).probs)
            info_source = "watching model"
        if self.session is not None:
            self.session.stepped(run_id, info)
        s = info.state
        belief = None if info.belief is None else tuple(float(b) for b in info.belief)
        event = SampleEvent(
            run_id=run_id,
            push=info.push,
            sample=info.step,
            global_sample=self.samples,
            force=(float(s[StateIndex.F_X]), float(s[StateIndex.F_Y])),
            displacement=float(s[StateIndex.Q_X]),
            perturbation=float(s[StateIndex.P]),
            belief=belief,
            concepts=CONCEPT_NAMES,
        )
        self.samples += 1
        self.job.samples = self.samples
        self.job.first_sample.set()
        self.sink.sample(event)
        layer, position = divmod(info.block, 3)
        self.job.emit(
            "sample",
            {
                "push": info.push,
                "step": info.step,
                "block": [layer, position],
                "force": list(event.force),
                "displacement_mm": 1000 * event.displacement,
                "perturbation_mm": 1000 * event.perturbation,
                "belief": None if belief is None else dict(zip(CONCEPT_NAMES, belief, strict=True)),
                "belief_source": info_source,
            },
        )

    def stop_requested(self) -> bool:
        return self.job.cancel_requested.is_set()


Summarise = Callable[[Any], dict[str, Any]]


class JobManager:
    """Starts, lists, cancels jobs. Session jobs run on their session's worker; the others on
    a pool of ``workers`` threads."""

    def __init__(
        self,
        store: TrialStore,
        sink: LiveSink,
        *,
        rrd_path: Callable[[int], Path | None] | None = None,
        code_version: str = "unknown",
        workers: int = 1,
        watcher: Callable[[], ConceptInference | None] | None = None,
        keep_finished: int = 100,
        stream_interval: float = 0.0,
    ) -> None:
        """``watcher`` gives the inference that watches pushes no model steers (exploration),
        so that people see a belief; called once, on the first such job. ``keep_finished``: the
        ended jobs held in memory (each with the tail of its event stream, about a megabyte); older
        ones are let go, their runs staying in the database, so a lab that runs for days holds a
        bounded number of jobs. ``stream_interval``: each job's :attr:`Job.stream_interval`."""
        if keep_finished < 1:
            raise ValueError(f"keep_finished must be at least 1, got {keep_finished}")
        self.keep_finished = keep_finished
        self.stream_interval = stream_interval
        self._forgotten: dict[int, int | None] = {}
        """Ended jobs let go: id -> run id (a few bytes each), to say where they went."""
        self.store = store
        self._watcher_factory = watcher
        self._watcher: ConceptInference | None = None
        self.sink = sink
        self.rrd_path = rrd_path
        self.code_version = code_version
        self._jobs: dict[int, Job] = {}
        self._next = 1
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="job")

    def get(self, job_id: int) -> Job:
        job = self._jobs.get(job_id)
        if job is None:
            if job_id in self._forgotten:
                run = self._forgotten[job_id]
                where = f": its run {run} is at /api/v1/runs/{run}" if run is not None else ""
                raise UnknownJob(
                    f"job {job_id} ended and is no longer held (the lab keeps the last {self.keep_finished} "
                    f"ended jobs){where}"
                )
            raise UnknownJob(f"no job {job_id}")
        return job

    def _let_go(self) -> None:
        """Forget the oldest ended jobs beyond ``keep_finished`` (a stream still reading one keeps
        its own reference and ends normally)."""
        with self._lock:
            ended = sorted(j.id for j in self._jobs.values() if j.terminal and j.ended.is_set())
            for job_id in ended[: max(0, len(ended) - self.keep_finished)]:
                self._forgotten[job_id] = self._jobs.pop(job_id).run_id

    def list(self) -> list[Job]:
        return sorted(self._jobs.values(), key=lambda j: j.id)

    def start(
        self,
        kind: str,
        params: dict[str, Any],
        experiment: Experiment,
        summarise: Summarise,
        session: Session | None = None,
    ) -> Job:
        """Claim the session, open the run, queue the job; returns it (status ``queued``)."""
        with self._lock:
            job = Job(
                self._next, kind, params, None if session is None else session.id, stream_interval=self.stream_interval
            )
            self._next += 1
        if session is not None:
            session.claim(job.id)  # SessionBusy: nothing was recorded
        try:
            session_kind = SessionKind.ROBOT if session is not None and session.kind == "robot" else SessionKind.SIM
            job.run_id = experiment.open(code_version=self.code_version, session=session_kind)
        except BaseException:
            if session is not None:
                session.release(job.id)
            raise
        with self._lock:
            self._jobs[job.id] = job
        job.status_event()
        self.sink.run_started(job.run_id, kind, None if session is None else str(session.id))

        def execute() -> None:
            self._execute(job, experiment, summarise, session)

        job.future = session.submit(execute) if session is not None else self._pool.submit(execute)
        return job

    def watcher(self) -> ConceptInference | None:
        if self._watcher is None and self._watcher_factory is not None:
            try:
                self._watcher = self._watcher_factory()
            except Exception:
                log.exception("the watching model could not be loaded: explorations stream no belief")
            self._watcher_factory = None
        return self._watcher

    def _execute(self, job: Job, experiment: Experiment, summarise: Summarise, session: Session | None) -> None:
        watcher = self.watcher() if job.kind == "exploration" and session is not None else None
        monitor = JobMonitor(job, self.sink, session, watcher, self.store)
        job.started_at = dt.datetime.now(dt.UTC)
        try:
            if job.cancel_requested.is_set():
                raise RunCancelled("cancelled before it started")
            job.status = "running"
            job.status_event()
            result = experiment.run(monitor)
            job.result = summarise(result)
            job.status = "finished"
            if job.run_id is not None:
                self.store.record_result(job.run_id, job.result)
        except RunCancelled as exc:
            job.status, job.error = ("interrupted", LAB_STOPPED) if job.lab_stopping else ("cancelled", str(exc))
        except Exception as exc:
            log.exception("job %s failed", job.id)
            job.status, job.error = "failed", f"{type(exc).__name__}: {exc}"
        finally:
            job.ended_at = dt.datetime.now(dt.UTC)
            self._finish(job, session)

    def _finish(self, job: Job, session: Session | None) -> None:
        run_id = job.run_id
        if run_id is not None:
            try:
                recorded = self.store.get_run(run_id).status
                if job.status == "interrupted" and recorded != db.RunStatus.INTERRUPTED:
                    self.store.close_run(run_id, db.RunStatus.INTERRUPTED, LAB_STOPPED)
                elif recorded == db.RunStatus.RUNNING:  # it ended before it ran
                    status = db.RunStatus.CANCELLED if job.status == "cancelled" else db.RunStatus.FAILED
                    self.store.close_run(run_id, status, job.error)
            except Exception:
                log.exception("closing run %s of job %s", run_id, job.id)
            self.sink.run_ended(run_id, job.status)
            path = self.rrd_path(run_id) if self.rrd_path is not None else None
            if path is not None and path.exists():
                try:
                    self.store.add_model_artifact(run_id, RECORDING_KIND, path, {"job": job.id})
                except Exception:
                    log.exception("listing the recording of run %s", run_id)
        if session is not None:
            session.release(job.id)
        job.status_event("end")
        job.compact()
        job.ended.set()
        self._let_go()
        release_freed_memory()  # what the job freed goes back to the system (server/ops/memory.py)

    def cancel(self, job_id: int) -> Job:
        """Ask ``job_id`` to stop (a finished job is left as it is)."""
        job = self.get(job_id)
        if not job.terminal:
            job.cancel_requested.set()
            job.emit("cancelling", {"id": job.id})
        return job

    def cancel_all(self, timeout: float = 30.0) -> None:
        """Stop every job because the lab stops: their runs close ``interrupted`` ("the lab
        stopped"), not ``cancelled`` (a user's cancel), with what they recorded kept."""
        for job in self.list():
            job.lab_stopping = True
            self.cancel(job.id)
        for job in self.list():
            if job.future is not None and not job.ended.wait(timeout):
                log.warning("job %s did not stop within %.0f s", job.id, timeout)
        self._pool.shutdown(wait=False, cancel_futures=True)


def exploration_summary(runs: Any) -> dict[str, Any]:
    return asdict(summarize(runs))


def training_summary(result: Any) -> dict[str, Any]:
    _model, report, folder = result
    doc = asdict(report)
    doc["model"] = folder.name
    return doc


def evaluation_summary(result: Any) -> dict[str, Any]:
    curve, cells = result
    return {
        "expected_max": curve.expected_max,
        "oracle_max": curve.oracle_max,
        "samples_to_90": curve.samples_to_90,
        "samples_to_90_oracle": curve.samples_to_90_oracle,
        "points": [asdict(p) for p in curve.points],
        "cells": len(cells),
    }
