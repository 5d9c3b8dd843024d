"""Sessions: a sim (or robot) rig the server owns, with one worker thread that runs every
command sent to it, in order (build the tower, reset it, run a job).

A *sim* session observes the tower exactly; a *robot* session's games play through the robot
driver (``JENGA_ROBOT_DRIVER``; ``jenga_core.robot.game.play_robot_game``, built per game by
``jenga_core.experiments.play.Games`` on the worker that runs the job, which owns the robot while
it plays): the controller sees and feels the pushed block's pose from the rig camera (segmented,
tracked), the wrist force through its noise and low-pass filter and the robot's own pose, and the
camera images with their segmentation go to the live viewers that show them
(:meth:`Session.camera`). Games are scored on the ground truth either way.
"""

from __future__ import annotations

import datetime as dt
import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.experiments.monitor import StepInfo
from jenga_core.experiments.observation import CameraView
from jenga_core.primitives.records import StateIndex
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.tower import TowerSim
from server.api.schemas import SessionKindName as SessionKind
from server.api.schemas import SessionStatus
from server.live.events import CameraEvent, LiveSink, camera_sinks
from server.live.hub import FramePublisher

log = logging.getLogger(__name__)

T = TypeVar("T")


class SessionError(Exception):
    """A request a session cannot take; ``status`` is the HTTP status it maps to."""

    status = 409


class UnknownSession(SessionError, LookupError):  # noqa: N818 - reads as the answer: unknown session
    status = 404


class SessionBusy(SessionError):  # noqa: N818
    status = 409


@dataclass
class Live:
    """What a session is doing now (written by its worker, read by the API)."""

    job_id: int | None = None
    run_id: int | None = None
    block: tuple[int, int] | None = None
    push: int | None = None
    step: int | None = None
    belief: dict[str, float] | None = None
    force: tuple[float, float] | None = None
    displacement: float | None = None
    """Metres along the push."""


@dataclass
class _Command:
    fn: Callable[[], Any]
    future: Future[Any] = field(default_factory=Future)


class Session:
    """One rig and its worker thread. Every command goes through :meth:`submit`'s queue."""

    def __init__(self, session_id: int, kind: SessionKind, seed: int, sink: LiveSink, frame_rate: float = 30.0) -> None:
        self.id = session_id
        self.kind: SessionKind = kind
        self.seed = seed
        self.sink = sink
        self.frame_rate = frame_rate
        self.created_at = dt.datetime.now(dt.UTC)
        self.status: SessionStatus = "starting"
        self.error: str | None = None
        self.sim: TowerSim | None = None
        self.live = Live()
        self._publisher: FramePublisher | None = None
        self._lock = threading.Lock()
        self._queue: queue.Queue[_Command | None] = queue.Queue()
        self._thread = threading.Thread(target=self._work, name=f"session-{session_id}", daemon=True)
        self._thread.start()
        self.ready = self.submit(self._build)

    # -- the worker --------------------------------------------------------------------
    def submit(self, fn: Callable[[], T]) -> Future[T]:
        """Queue ``fn`` to run on the session's worker; its future holds the result."""
        if self.status == "closed":
            raise SessionError(f"session {self.id} is closed")
        cmd = _Command(fn)
        self._queue.put(cmd)
        return cmd.future

    def _work(self) -> None:
        while True:
            cmd = self._queue.get()
            if cmd is None:
                return
            if not cmd.future.set_running_or_notify_cancel():
                continue
            try:
                cmd.future.set_result(cmd.fn())
            except BaseException as exc:  # the future carries it to whoever waits
                cmd.future.set_exception(exc)

    def _build(self) -> None:
        try:
            self.attach(TowerSim(TowerSpec.sample(self.seed)))
        except Exception as exc:
            self.status, self.error = "failed", f"{type(exc).__name__}: {exc}"
            raise
        with self._lock:
            if self.status != "closed":
                self.status = "idle" if self.live.job_id is None else "busy"

    # -- the tower ----------------------------------------------------------------------
    def attach(self, sim: TowerSim) -> None:
        """Show ``sim`` as this session's tower from now on (called on the worker)."""
        if self._publisher is not None:
            self._publisher.detach()
        self.sim = sim
        self._publisher = FramePublisher(str(self.id), sim, self.sink, self.frame_rate)

    def reset(self) -> Future[None]:
        """Rebuild the tower from the session's seed (refused while a job runs)."""
        with self._lock:
            if self.live.job_id is not None:
                raise SessionBusy(f"session {self.id} is busy with job {self.live.job_id}: cancel it first")
            if self.status == "closed":
                raise SessionError(f"session {self.id} is closed")
            self.status = "starting"
        return self.submit(self._build)

    # -- jobs ---------------------------------------------------------------------------
    def claim(self, job_id: int) -> None:
        """Mark the session busy with ``job_id``; raises :class:`SessionBusy` if it has one."""
        with self._lock:
            if self.status in ("closed", "failed"):
                raise SessionError(f"session {self.id} is {self.status}: create a new one or reset it")
            if self.live.job_id is not None:
                raise SessionBusy(f"session {self.id} is busy with job {self.live.job_id}")
            self.live = Live(job_id=job_id)
            self.status = "busy" if self.status != "starting" else "starting"

    def release(self, job_id: int) -> None:
        with self._lock:
            if self.live.job_id == job_id:
                self.live = Live(run_id=self.live.run_id)
                if self.status == "busy":
                    self.status = "idle"

    def stepped(self, run_id: int, info: StepInfo) -> None:
        """A push step of the running job (called on the worker)."""
        b = BlockId.from_index(info.block)
        belief, state = info.belief, info.state
        probs = None if belief is None else {c.label: float(belief[int(c)]) for c in Concept}
        with self._lock:
            job_id = self.live.job_id
            self.live = Live(
                job_id=job_id,
                run_id=run_id,
                block=(b.layer, int(b.position)),
                push=info.push,
                step=info.step,
                belief=probs,
                force=(float(state[StateIndex.F_X]), float(state[StateIndex.F_Y])),
                displacement=float(state[StateIndex.Q_X]),
            )
        if self._publisher is not None:
            self._publisher.pushed = info.block
            self._publisher.belief = None if belief is None else np.asarray(belief, dtype=float)

    def camera(self, view: CameraView) -> None:
        """A camera image of the running job's push (called on the worker): to every live viewer
        that shows camera images. Never raises into the game."""
        event = CameraEvent(
            run_id=view.run_id,
            push=view.push,
            sample=view.step,
            global_sample=view.sample,
            patch=view.patch,
            labels=view.labels,
            tracked=view.tracked,
        )
        for sink in camera_sinks(self.sink):
            try:
                sink.camera(event)
            except Exception:
                log.exception("camera sink %s failed", type(sink).__name__)

    def close(self) -> None:
        """Stop the worker after what is queued, and take the tower off the viewers."""
        with self._lock:
            if self.status == "closed":
                return
            self.status = "closed"
        self._queue.put(None)
        if self._publisher is not None:
            self._publisher.detach()
        self.sink.session_closed(str(self.id))

    def join(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the worker to stop; True if it did."""
        self._thread.join(timeout)
        return not self._thread.is_alive()


class SessionManager:
    """The server's sessions by id."""

    def __init__(self, sink: LiveSink, frame_rate: float = 30.0, max_sessions: int = 16) -> None:
        self.sink = sink
        self.frame_rate = frame_rate
        self.max_sessions = max_sessions
        self._sessions: dict[int, Session] = {}
        self._next = 1
        self._lock = threading.Lock()

    def create(self, kind: SessionKind, seed: int) -> Session:
        with self._lock:
            open_ = [s for s in self._sessions.values() if s.status != "closed"]
            if len(open_) >= self.max_sessions:
                raise SessionError(f"{len(open_)} sessions are open (at most {self.max_sessions}): close one first")
            session = Session(self._next, kind, seed, self.sink, self.frame_rate)
            self._sessions[session.id] = session
            self._next += 1
            return session

    def get(self, session_id: int) -> Session:
        session = self._sessions.get(session_id)
        if session is None:
            raise UnknownSession(f"no session {session_id}")
        return session

    def list(self) -> list[Session]:
        return sorted(self._sessions.values(), key=lambda s: s.id)

    def close(self, session_id: int) -> Session:
        session = self.get(session_id)
        session.close()
        return session

    def close_all(self, timeout: float = 10.0) -> None:
        for session in self.list():
            session.close()
        for session in self.list():
            if not session.join(timeout):
                log.warning("session %s did not stop within %.0f s", session.id, timeout)
