"""``jenga soak`` (``make soak``): sessions exploring side by side for minutes while clients read
the API and the event streams, as a lab running for days would be used.

Each session runs explorations back to back; each client loops over the run list, a session's
live state, the job list and a job's event stream (read for a moment, then dropped mid-stream,
as a browser tab closed). Printed: throughput (samples a second, all sessions and each), errors
(5xx answers, failed requests, failed jobs), samples lost (samples a job streamed against
samples its run holds, for every finished job: must be 0), and the server's memory over time
(resident set size, sampled 30 times; "stops growing" when the last third grew under 1% of its
size then; the growth of each third is printed in MB a minute).
"""

from __future__ import annotations

import itertools
import os
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http import HTTPStatus
from pathlib import Path

import httpx
from fastapi import FastAPI

from server.app import create_app
from server.job import Job
from server.ops.memory import allocator
from server.serving import serving
from server.settings import Settings

MIN_READINGS = 4
"""Memory readings (besides the one after the jobs were cancelled) a soak needs before it tells
whether its memory settled and how fast each third grew."""


@dataclass(frozen=True)
class SoakReading:
    """One memory reading while the soak runs: ``seconds`` from its start, the resident memory
    (MB), samples explored so far, jobs ended, client requests made and errors seen."""

    seconds: float
    rss_mb: float
    samples: int
    jobs_ended: int
    requests: int
    errors: int


@dataclass(frozen=True)
class SoakResult:
    sessions: int
    clients: int
    keep_jobs: int
    seconds: float
    samples: int
    samples_per_second: float
    per_session_samples_per_second: list[float]
    jobs_finished: int
    jobs_failed: int
    requests: int
    stream_drops: int
    errors: int
    error_examples: list[str]
    samples_lost: int
    allocator: str = "unknown"
    """The C allocator of the lab's process (:func:`server.ops.memory.allocator`)."""
    rss_mb: list[float] = field(default_factory=list)
    """Resident memory of this process (server and clients), sampled evenly over the soak, and
    once more after its jobs were cancelled."""
    rss_seconds: list[float] = field(default_factory=list)
    """When each of ``rss_mb`` was taken, seconds from the soak's start."""

    @property
    def memory_settled(self) -> bool:
        """The last third of the soak grew the memory by under 1% of its size then."""
        mb = self.rss_mb[:-1]  # the last was taken after the jobs were cancelled
        if len(mb) < MIN_READINGS:
            return False
        third = mb[2 * (len(mb) - 1) // 3]
        return mb[-1] - third < 0.01 * third

    @property
    def growth_mb_per_minute(self) -> list[float]:
        """The memory's growth over each third of the soak, MB a minute (the samples are even in
        time; the last, taken after the jobs were cancelled, is left out)."""
        mb, t = self.rss_mb[:-1], self.rss_seconds[:-1]
        if len(mb) < MIN_READINGS or len(t) != len(mb):
            return []
        cuts = [0, (len(mb) - 1) // 3, 2 * (len(mb) - 1) // 3, len(mb) - 1]
        return [60 * (mb[b] - mb[a]) / (t[b] - t[a]) for a, b in itertools.pairwise(cuts)]


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


@dataclass
class _Tally:
    lock: threading.Lock = field(default_factory=threading.Lock)
    requests: int = 0
    drops: int = 0
    errors: list[str] = field(default_factory=list)

    def error(self, what: str) -> None:
        with self.lock:
            self.errors.append(what)


def _client(url: str, sessions: list[int], stop: threading.Event, tally: _Tally, seed: int) -> None:
    rng = random.Random(seed)
    with httpx.Client(base_url=f"{url}/api/v1", timeout=30) as http:
        while not stop.is_set():
            try:
                calls = [("/runs", {"limit": 50}), (f"/sessions/{rng.choice(sessions)}/live", {}), ("/jobs", {})]
                for path, params in calls:
                    r = http.get(path, params=params)
                    with tally.lock:
                        tally.requests += 1
                    if r.status_code >= HTTPStatus.INTERNAL_SERVER_ERROR:
                        tally.error(f"{r.status_code} on {path}: {r.text[:200]}")
                running = [j["id"] for j in http.get("/jobs", params={"status": "running"}).json()]
                if running:
                    with http.stream("GET", f"/jobs/{rng.choice(running)}/events") as stream:
                        for n, _line in enumerate(stream.iter_lines()):
                            if n > rng.randint(5, 200) or stop.is_set():
                                break  # dropped mid-stream, as a closed tab
                    with tally.lock:
                        tally.drops += 1
            except httpx.HTTPError as exc:
                tally.error(f"{type(exc).__name__}: {exc}")


@dataclass(frozen=True)
class _Ended:
    """What the soak keeps of an ended job (the lab lets ended jobs go: keep only this)."""

    session: int
    samples: int
    status: str
    error: str | None
    run_id: int | None


def _ended(session: int, job: Job) -> _Ended:
    return _Ended(session, job.samples, job.status, job.error, job.run_id)


def _account(
    app: FastAPI, ended: list[_Ended], sessions: list[int], wall: float, tally: _Tally
) -> tuple[list[float], int, int, int]:
    """Per session samples a second; jobs finished and failed; samples lost by finished jobs."""
    finished, failed, lost = 0, 0, 0
    samples = dict.fromkeys(sessions, 0)
    store = app.state.store
    for job in ended:
        samples[job.session] += job.samples
        finished += job.status == "finished"
        failed += job.status == "failed"
        if job.status == "failed":
            tally.error(f"job of run {job.run_id} failed: {job.error}")
        if job.status == "finished" and job.run_id is not None:
            lost += max(0, job.samples - store.count_samples(job.run_id))
    return [samples[sid] / wall for sid in sessions], finished, failed, lost


def soak(
    folder: Path,
    *,
    sessions: int = 4,
    clients: int = 20,
    seconds: float = 600.0,
    keep_jobs: int = 10,
    max_pushes: int | None = None,
    progress: Callable[[SoakReading], None] | None = None,
) -> SoakResult:
    """Run the soak in ``folder`` (a fresh lab there); see the module. ``keep_jobs``: the ended
    jobs the lab holds (``JENGA_KEEP_JOBS``); a soak of minutes ends tens of jobs, so it holds few
    to show that memory stops growing once they are let go, not only that it grows slowly.
    ``max_pushes``: each job's exploration stops after that many (None: its whole tower).
    ``progress`` is called with each memory reading as it is taken (a soak runs for hours)."""
    settings = Settings(data_dir=folder, viewers=False, max_sessions=sessions, keep_jobs=keep_jobs)
    app = create_app(settings)
    tally = _Tally()
    stop = threading.Event()
    rss: list[float] = []
    rss_t: list[float] = []
    with serving(app) as url, httpx.Client(base_url=f"{url}/api/v1", timeout=60) as http:
        ids = [http.post("/sessions", json={"kind": "sim", "seed": k}).json()["id"] for k in range(sessions)]
        for sid in ids:
            app.state.sessions.get(sid).ready.result(timeout=120)
        current: dict[int, Job] = {}
        """Each session's running job (the soak holds these few, not the ended ones)."""
        ended: list[_Ended] = []
        threads = [
            threading.Thread(target=_client, args=(url, ids, stop, tally, k), daemon=True) for k in range(clients)
        ]
        t0 = time.monotonic()
        for t in threads:
            t.start()
        seed = 0
        while (now := time.monotonic()) - t0 < seconds:
            for sid in ids:  # keep every session exploring
                last = current.get(sid)
                if last is None or last.terminal:
                    if last is not None:
                        ended.append(_ended(sid, last))  # seen at once: long before the lab lets it go
                    seed += 1
                    body: dict[str, object] = {"session_id": sid, "towers": 1, "seed": seed}
                    if max_pushes is not None:
                        body["max_pushes"] = max_pushes
                    current[sid] = app.state.jobs.get(http.post("/jobs/explorations", json=body).json()["id"])
            if not rss or now - t0 >= len(rss) * seconds / 30:
                rss.append(_rss_mb())
                rss_t.append(now - t0)
                if progress is not None:
                    with tally.lock:
                        requests, errors = tally.requests, len(tally.errors)
                    done = sum(job.samples for job in ended) + sum(job.samples for job in current.values())
                    progress(SoakReading(now - t0, rss[-1], done, len(ended), requests, errors))
            current[ids[0]].ended.wait(0.5)
        wall = time.monotonic() - t0
        stop.set()
        for t in threads:
            t.join(60)
        for sid in ids:
            current[sid].cancel_requested.set()
        for sid in ids:
            current[sid].ended.wait(120)
            ended.append(_ended(sid, current[sid]))
        rss.append(_rss_mb())
        rss_t.append(time.monotonic() - t0)
        per_session, finished, failed, lost = _account(app, ended, ids, wall, tally)
    total = int(sum(per_session) * wall + 0.5)
    return SoakResult(
        sessions=sessions,
        clients=clients,
        keep_jobs=keep_jobs,
        seconds=wall,
        samples=total,
        samples_per_second=total / wall,
        per_session_samples_per_second=per_session,
        jobs_finished=finished,
        jobs_failed=failed,
        requests=tally.requests,
        stream_drops=tally.drops,
        errors=len(tally.errors),
        error_examples=tally.errors[:5],
        samples_lost=lost,
        allocator=allocator(),
        rss_mb=rss,
        rss_seconds=rss_t,
    )
