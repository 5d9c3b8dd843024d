"""A job's state and its event stream: what a job is doing, how far it has got, and the
bounded log of events that its Server-Sent-Event streams follow.

The :class:`~server.jobs.JobManager` creates and runs jobs; the
:class:`~server.job_monitor.JobMonitor` of a running job fills in its progress and events.
Events reach the streams' event loops in batches, so a job that emits fast costs each loop
few wake-ups.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import threading
from collections import deque
from concurrent.futures import Future
from typing import Any

TERMINAL = ("finished", "failed", "cancelled", "interrupted")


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
