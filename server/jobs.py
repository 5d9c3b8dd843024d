"""Jobs: an exploration, a training run or a game series, started over REST, run on a
session's worker (or, needing no rig, on the job pool), followed over Server-Sent Events.

A job opens its run in the trial database before the ``POST`` answers (so the answer carries
the run id and a bad request records nothing), then runs it under a :class:`~server.job_monitor.JobMonitor`:
progress, each new tower, each push step (to the session, the live viewers and the job's
event stream). Cancelling sets a flag the experiment checks at every push step: the run closes
as ``cancelled`` with every finished push recorded.
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Protocol

from jenga_core.inference.belief import ConceptInference
from jenga_core.store import schema as db
from jenga_core.store.cancelled import RunCancelled
from jenga_core.store.schema import SessionKind
from jenga_core.store.store import TrialStore
from server.job import Job
from server.job_monitor import JobMonitor
from server.live.events import LiveSink
from server.ops.memory import release_freed_memory
from server.sessions import Session

# Job and the summaries are importable from here too: the routes start jobs with them.
__all__ = [
    "LAB_STOPPED",
    "RECORDING_KIND",
    "Experiment",
    "Job",
    "JobError",
    "JobManager",
    "Summarise",
    "UnknownJob",
]

log = logging.getLogger(__name__)

LAB_STOPPED = "the lab stopped"
"""The error of a run that was going when the lab stopped (SIGTERM, Ctrl-C): ``interrupted``."""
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
        outcome = "failed"
        try:
            if job.cancel_requested.is_set():
                raise RunCancelled("cancelled before it started")
            job.status = "running"
            job.status_event()
            result = experiment.run(monitor)
            job.result = summarise(result)
            if job.run_id is not None:
                self.store.record_result(job.run_id, job.result)
            outcome = "finished"
        except RunCancelled as exc:
            outcome, job.error = ("interrupted", LAB_STOPPED) if job.lab_stopping else ("cancelled", str(exc))
        except Exception as exc:
            log.exception("job %s failed", job.id)
            outcome, job.error = "failed", f"{type(exc).__name__}: {exc}"
        finally:
            job.ended_at = dt.datetime.now(dt.UTC)
            self._finish(job, session, outcome)

    def _finish(self, job: Job, session: Session | None, outcome: str) -> None:
        """Close the job's run as ``outcome`` says, release its session, and only then give the
        job its terminal status: a client that sees it ended may start the next job on the
        session at once."""
        run_id = job.run_id
        if run_id is not None:
            try:
                recorded = self.store.get_run(run_id).status
                if outcome == "interrupted" and recorded != db.RunStatus.INTERRUPTED:
                    self.store.close_run(run_id, db.RunStatus.INTERRUPTED, LAB_STOPPED)
                elif recorded == db.RunStatus.RUNNING:  # it ended before it ran
                    status = db.RunStatus.CANCELLED if outcome == "cancelled" else db.RunStatus.FAILED
                    self.store.close_run(run_id, status, job.error)
            except Exception:
                log.exception("closing run %s of job %s", run_id, job.id)
            self.sink.run_ended(run_id, outcome)
            path = self.rrd_path(run_id) if self.rrd_path is not None else None
            if path is not None and path.exists():
                try:
                    self.store.add_model_artifact(run_id, RECORDING_KIND, path, {"job": job.id})
                except Exception:
                    log.exception("listing the recording of run %s", run_id)
        if session is not None:
            session.release(job.id)
        job.status = outcome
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
