"""``jenga bench server``: pose latency to a viser client, REST read latency over 10,000 runs,
and how many sessions run side by side at full rate on this machine. ``jenga bench streams``: a
session's rate while a hundred browsers follow its job's event stream."""

from __future__ import annotations

import multiprocessing as mp
import resource
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from jenga_core.bench.store import fill_runs
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.job import Job
from server.live.viser_view import ViserView
from server.ops.crowd import crowd_process
from server.ops.viser_latency import measure_pose_latency
from server.serving import serving
from server.settings import Settings


@dataclass(frozen=True)
class SessionRate:
    """``sessions`` exploring side by side: push samples a second of each, over the window."""

    sessions: int
    samples_per_second: list[float]
    window_s: float


@dataclass(frozen=True)
class ServerBench:
    pose_latency_p50_ms: float
    pose_latency_p95_ms: float
    pose_latency_max_ms: float
    pose_frames: int
    pose_received: int
    runs_in_database: int
    rest_requests: int
    rest_p50_ms: float
    rest_p95_ms: float
    rest_sorted_p50_ms: float
    rest_sorted_p95_ms: float
    """The run list sorted by a summary metric and filtered on a nested parameter (target: p95 20 ms)."""
    session_rates: list[SessionRate]
    full_rate_sessions: int
    """The most sessions whose every one kept ``full_rate_fraction`` of one session's rate."""
    full_rate_fraction: float


def bench_pose_latency(frames: int = 300, rate: float = 30.0) -> tuple[float, float, float, int, int]:
    """Physics-step stamp to a connected websocket client decoding the pose (seconds)."""
    with ViserView("127.0.0.1", 0) as view:
        r = measure_pose_latency(view, n_frames=frames, rate=rate)
    return r.p50, r.p95, r.max, r.frames, r.received


def rest_client(url: str, runs: int, requests: int) -> tuple[list[float], list[float]]:
    """The client of :func:`bench_rest`, in a process of its own (as a browser is): latencies (s)
    of ``requests`` pages newest first (a kind filter every other one) and as many sorted by a
    summary metric and filtered on a nested parameter."""
    plain, sorted_ = [], []
    with httpx.Client(base_url=url, timeout=30) as client:
        client.get("/api/v1/runs").raise_for_status()  # warm
        for i in range(requests):
            params: dict[str, Any] = {"limit": 50, "offset": (i * 50) % runs} | ({"kind": "game"} if i % 2 else {})
            t0 = time.perf_counter()
            client.get("/api/v1/runs", params=params).raise_for_status()
            plain.append(time.perf_counter() - t0)
            params = {"limit": 50, "offset": 50 * (i % 10), "sort": "summary.score_mean"}
            params["param"] = "config.max_pushes=8"
            t0 = time.perf_counter()
            client.get("/api/v1/runs", params=params).raise_for_status()
            sorted_.append(time.perf_counter() - t0)
    return plain, sorted_


def bench_rest(folder: Path, runs: int = 10_000, requests: int = 200) -> tuple[int, list[float], list[float]]:
    """Latencies (s) of ``GET /api/v1/runs`` pages of 50 runs over HTTP against a server whose
    database holds ``runs`` runs, from a client process (:func:`rest_client`): newest first,
    and sorted by a summary metric and filtered on a nested parameter (``sort=summary.score_mean``,
    ``param=config.max_pushes=8``), each page with its total count."""
    settings = Settings(data_dir=folder, viewers=False)
    store = TrialStore.open(settings.database)
    fill_runs(store, runs)
    total = store.count_runs()
    store.close()
    with serving(create_app(settings)) as url, mp.get_context("spawn").Pool(1) as pool:
        plain, sorted_ = pool.apply(rest_client, (url, runs, requests))
    return total, plain, sorted_


def bench_sessions(folder: Path, counts: tuple[int, ...] = (1, 2, 3), window_s: float = 20.0) -> list[SessionRate]:
    """For each count, that many sessions explore side by side (viewers on, as served); each
    one's push samples over ``window_s`` seconds after its first sample."""
    out = []
    for n in counts:
        settings = Settings(data_dir=folder / f"sessions-{n}", viser_port=0, rerun_web_port=0, rerun_grpc_port=0)
        app = create_app(settings)
        with serving(app) as url, httpx.Client(base_url=f"{url}/api/v1", timeout=60) as client:
            ids = [client.post("/sessions", json={"seed": k}).json()["id"] for k in range(n)]
            for sid in ids:
                app.state.sessions.get(sid).ready.result(timeout=120)
            jobs = [
                app.state.jobs.get(
                    client.post("/jobs/explorations", json={"session_id": sid, "towers": 3}).json()["id"]
                )
                for sid in ids
            ]
            for j in jobs:  # the window opens once every session streams (its tower is built)
                if not j.first_sample.wait(120):
                    raise RuntimeError(f"job {j.id} streamed no sample within 120 s: {j.error}")
            before = [j.samples for j in jobs]
            t0 = time.perf_counter()
            time.sleep(window_s)  # the measurement window
            elapsed = time.perf_counter() - t0
            rates = [(j.samples - b) / elapsed for j, b in zip(jobs, before, strict=True)]
            for j in jobs:
                client.post(f"/jobs/{j.id}/cancel")
            for j in jobs:
                j.ended.wait(60)
        out.append(SessionRate(n, rates, elapsed))
    return out


def bench_server(folder: Path, runs: int = 10_000, window_s: float = 20.0, fraction: float = 0.8) -> ServerBench:
    p50, p95, worst, frames, received = bench_pose_latency()
    total, lat, sorted_lat = bench_rest(folder / "rest", runs)
    rates = bench_sessions(folder, window_s=window_s)
    single = float(np.mean(rates[0].samples_per_second))
    full = max((r.sessions for r in rates if min(r.samples_per_second) >= fraction * single), default=0)
    return ServerBench(
        pose_latency_p50_ms=1000 * p50,
        pose_latency_p95_ms=1000 * p95,
        pose_latency_max_ms=1000 * worst,
        pose_frames=frames,
        pose_received=received,
        runs_in_database=total,
        rest_requests=len(lat),
        rest_p50_ms=1000 * statistics.median(lat),
        rest_p95_ms=1000 * float(np.percentile(lat, 95)),
        rest_sorted_p50_ms=1000 * statistics.median(sorted_lat),
        rest_sorted_p95_ms=1000 * float(np.percentile(sorted_lat, 95)),
        session_rates=rates,
        full_rate_sessions=full,
        full_rate_fraction=fraction,
    )


@dataclass(frozen=True)
class StreamBench:
    """One session exploring; its push samples a second alone (``before`` and ``after``) and while
    ``clients`` streams follow its job's events from another process (``crowded``), each window
    ``window_s`` long. ``streamed``: the sample events the job emitted in the crowded window;
    ``received``: how many of those each client got (all of them, when nothing is lost).
    ``server_cores``: the CPU the lab's process used in each window (before, crowded, after), in
    cores (CPU seconds a second); ``crowd_cores``: the clients' process over its life (connect,
    the window, leaving), in cores: on a machine where they share the lab's cores, what they
    take is not the server's doing."""

    clients: int
    window_s: float
    before: float
    crowded: float
    after: float
    streamed: int
    received: list[int]
    server_cores: tuple[float, float, float]
    crowd_cores: float
    control: tuple[float, float, float]
    """The same three windows' rates in a lab that no client follows: the rate each part of the
    exploration has alone (pushes differ in cost, so the windows differ)."""
    control_cores: tuple[float, float, float]

    @property
    def kept_rate(self) -> float:
        """The crowded rate as a fraction of the control's rate over the same window."""
        return self.crowded / self.control[1]

    @property
    def lossless(self) -> bool:
        return min(self.received) == self.streamed


def _crowded(job: Job, url: str, clients: int, rate: Callable[[], float]) -> tuple[float, int, list[int], float]:
    """The crowded window of :func:`bench_streams`: ``clients`` streams follow ``job`` from a process
    of their own; the rate, the samples streamed while all followed, how many each got, and the
    cores the clients' process used over its life."""
    ctx = mp.get_context("spawn")
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    window, out = ctx.Array("q", [-1, -1]), ctx.Queue()
    path = f"/api/v1/jobs/{job.id}/events?after={job.last_seq}"
    crowd = ctx.Process(target=crowd_process, args=(url, path, clients, window, out), daemon=True)
    crowd.start()
    try:
        if not job.wait_followed(clients, 120):
            raise RuntimeError(f"only {job.subscribers} of {clients} streams connected within 120 s")
        window[0] = job.last_seq
        crowded = rate()
        window[1] = job.last_seq
        kept = job.kept_events(window[0], window[1])
        if not kept or kept[0]["seq"] != window[0] + 1:
            raise RuntimeError("the crowded window outlasted the events a job keeps: shorten --window")
        streamed = sum(e["type"] == "sample" for e in kept)
        counts = out.get(timeout=120)
    finally:
        crowd.join(60)
        if crowd.is_alive():
            crowd.kill()
            crowd.join(10)
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
    if isinstance(counts, str):
        raise RuntimeError(f"the clients failed: {counts}")
    return crowded, streamed, counts, cpu / (time.perf_counter() - t0)


@dataclass(frozen=True)
class _Windows:
    rates: tuple[float, float, float]
    cores: tuple[float, float, float]
    streamed: int
    received: list[int]
    crowd_cores: float


def _stream_windows(folder: Path, clients: int, window_s: float) -> _Windows:
    """One served lab (viewers on), one session exploring towers from seed 0: its rate over three
    windows, ``clients`` streams following its job in the middle one (none: the control)."""
    folder.mkdir(parents=True, exist_ok=True)
    settings = Settings(data_dir=folder, viser_port=0, rerun_web_port=0, rerun_grpc_port=0)
    app = create_app(settings)
    with serving(app) as url, httpx.Client(base_url=f"{url}/api/v1", timeout=60) as client:
        sid = client.post("/sessions", json={"seed": 0}).json()["id"]
        app.state.sessions.get(sid).ready.result(timeout=120)
        body = {"session_id": sid, "towers": 20}
        job = app.state.jobs.get(client.post("/jobs/explorations", json=body).json()["id"])
        if not job.first_sample.wait(120):
            raise RuntimeError(f"job {job.id} streamed no sample within 120 s: {job.error}")

        cores: list[float] = []

        def rate() -> float:
            start, t0, cpu0 = job.samples, time.perf_counter(), time.process_time()
            time.sleep(window_s)  # the measurement window
            seconds = time.perf_counter() - t0
            cores.append((time.process_time() - cpu0) / seconds)
            return (job.samples - start) / seconds

        before = rate()
        if clients:
            crowded, streamed, counts, crowd_cores = _crowded(job, url, clients, rate)
            job.wait_unsubscribed(60)
        else:
            crowded, streamed, counts, crowd_cores = rate(), 0, [], 0.0
        after = rate()
        if job.terminal:
            raise RuntimeError(f"job {job.id} ended during the bench ({job.status}): the windows are too long")
        client.post(f"/jobs/{job.id}/cancel")
        job.ended.wait(60)
    return _Windows((before, crowded, after), (cores[0], cores[1], cores[2]), streamed, counts, crowd_cores)


def bench_streams(folder: Path, clients: int = 100, window_s: float = 20.0) -> StreamBench:
    """A control lab, then a crowded one, each with one session exploring the same towers
    (the exploration is deterministic, so the same windows meet the same pushes): the rate over a
    window alone, over one while ``clients`` streams follow its job (from a process of their own,
    as browsers are; the control has none) and over one after they left."""
    control = _stream_windows(folder / "control", 0, window_s)
    crowd = _stream_windows(folder / "crowd", clients, window_s)
    before, crowded, after = crowd.rates
    return StreamBench(
        clients,
        window_s,
        before,
        crowded,
        after,
        crowd.streamed,
        crowd.received,
        crowd.cores,
        crowd.crowd_cores,
        control.rates,
        control.cores,
    )
