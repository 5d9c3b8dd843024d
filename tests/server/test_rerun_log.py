from __future__ import annotations

import os
import queue
import socket
import subprocess
import threading
import time
import urllib.request
import warnings
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import numpy as np
import pytest
from rerun.chunk import RrdReader, StoreEntry

from server.live import rerun_log
from server.live.events import BlockBox, LiveSink, SampleEvent, TowerFrame
from server.live.rerun_entities import (
    APPLICATION_ID,
    BELIEF_BARS,
    DISPLACEMENT,
    FORCE_X,
    FORCE_Y,
    PERTURBATION,
    belief_entity,
    recording_id,
)
from server.live.rerun_log import RerunLog
from server.live.rerun_viewer import RerunPortInUseError, rerun_binary
from server.serving import free_port

CONCEPTS = ("free", "stuck", "loose block")


def assert_nothing_listens(port: int) -> None:
    """A server could bind ``port`` on loopback now (SO_REUSEADDR: closed connections in
    TIME_WAIT do not count, a listener does)."""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))


def listening_addresses(port: int) -> set[str]:
    """The IPv4 addresses something listens on at ``port`` (Linux: /proc/net/tcp; IPv6
    listeners show as "v6")."""
    found = set()
    for table, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        if not os.path.exists(table):
            continue
        with open(table) as f:
            next(f)
            for line in f:
                local, state = line.split()[1], line.split()[3]
                address, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                    found.add("v6" if v6 else socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


def make_samples(run_id: int, n: int, *, seed: int, pushes: int = 3) -> list[SampleEvent]:
    """``n`` samples over ``pushes`` pushes; the first push explores (no belief)."""
    rng = np.random.default_rng(seed)
    per_push = -(-n // pushes)
    events = []
    for g in range(n):
        push, sample = divmod(g, per_push)
        belief = None
        if push > 0:
            b = rng.dirichlet(np.ones(len(CONCEPTS)))
            belief = tuple(float(x) for x in b)
        events.append(
            SampleEvent(
                run_id=run_id,
                push=push,
                sample=sample,
                global_sample=g,
                force=(float(rng.normal(0.0, 0.5)) + run_id, float(rng.normal(0.0, 0.1))),
                displacement=sample * 1e-3,
                perturbation=float(rng.uniform(0.0, 2e-3)),
                belief=belief,
                concepts=CONCEPTS,
            )
        )
    return events


def read_entities(path: Path, store: StoreEntry | None = None) -> dict[str, dict[int, tuple[int, object]]]:
    """entity path -> {sample: (push, value)} of the non-static rows of one recording."""
    out: dict[str, dict[int, tuple[int, object]]] = {}
    reader = RrdReader(path)
    for chunk in reader.stream(store=store).to_chunks():
        if chunk.is_static:
            continue
        columns = chunk.to_record_batch().to_pydict()
        values_key = next(k for k in columns if k.startswith(("Scalars:", "BarChart:values")))
        rows = out.setdefault(chunk.entity_path, {})
        for sample, push, value in zip(columns["sample"], columns["push"], columns[values_key], strict=True):
            rows[int(sample)] = (int(push), value)
    return out


def scalar_series(entities: dict[str, dict[int, tuple[int, object]]], entity: str) -> dict[int, float]:
    rows = entities[f"/{entity}"]
    series = {}
    for sample, (_, value) in rows.items():
        assert isinstance(value, list)
        assert len(value) == 1
        series[sample] = float(value[0])
    return series


def assert_run_file(log: RerunLog, run_id: int, events: list[SampleEvent]) -> None:
    path = log.rrd_path(run_id)
    assert path == log.rrd_dir / f"run-{run_id}.rrd"
    reader = RrdReader(path)
    recordings = reader.recordings()
    assert [(r.application_id, r.recording_id) for r in recordings] == [(APPLICATION_ID, recording_id(run_id))]
    assert recording_id(run_id) == f"jenga-run-{run_id}"
    assert reader.blueprints(), "the run's blueprint is saved with it"
    entities = read_entities(path)

    assert scalar_series(entities, FORCE_X) == {e.global_sample: e.force[0] for e in events}
    assert scalar_series(entities, FORCE_Y) == {e.global_sample: e.force[1] for e in events}
    assert scalar_series(entities, DISPLACEMENT) == pytest.approx(
        {e.global_sample: e.displacement * 1e3 for e in events}
    )
    assert scalar_series(entities, PERTURBATION) == pytest.approx(
        {e.global_sample: e.perturbation * 1e3 for e in events}
    )
    assert {s: push for s, (push, _) in entities[f"/{FORCE_X}"].items()} == {e.global_sample: e.push for e in events}

    with_belief = [e for e in events if e.belief is not None]
    assert with_belief, "the test logs beliefs"
    bars = entities[f"/{BELIEF_BARS}"]
    assert set(bars) == {e.global_sample for e in with_belief}
    for e in with_belief:
        assert e.belief is not None
        push, value = bars[e.global_sample]
        assert push == e.push
        assert isinstance(value, list)
        assert len(value) == 1
        tensor = value[0]
        assert tensor["shape"] == [len(CONCEPTS)]
        assert tensor["buffer"] == pytest.approx(list(e.belief))
    for k, concept in enumerate(CONCEPTS):
        series = scalar_series(entities, belief_entity(concept).lstrip("/"))
        assert series == pytest.approx({e.global_sample: e.belief[k] for e in with_belief if e.belief is not None})


@pytest.fixture
def file_log(tmp_path: Path) -> Iterator[RerunLog]:
    log = RerunLog(tmp_path / "rrd", serve=False)
    yield log
    log.close()


def log_run(log: RerunLog, run_id: int, events: list[SampleEvent]) -> None:
    log.run_started(run_id, "exploration", "session-a")
    for e in events:
        log.sample(e)
    log.run_ended(run_id, "finished")
    assert log.flush(timeout_s=20)


def test_samples_of_a_run_land_in_its_rrd_file(file_log: RerunLog) -> None:
    sink: LiveSink = file_log  # mypy checks the Protocol
    # the tower is viser's: sessions and frames leave no trace here
    sink.session_opened("session-a", [BlockBox(0, 0, (0.075, 0.025, 0.015))], 0.005)
    frame = TowerFrame(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros(3), 0, None, 0.0, 0.0)
    sink.frame("session-a", frame)
    sink.session_closed("session-a")
    events = make_samples(3, 120, seed=1)
    log_run(file_log, 3, events)
    assert sorted(p.name for p in file_log.rrd_dir.iterdir()) == ["run-3.rrd"]
    assert file_log.viewer_url is None
    assert file_log.grpc_url is None
    assert file_log.dropped_samples == 0
    assert_run_file(file_log, 3, events)


def test_belief_bars_logged_row_by_row_are_the_same(file_log: RerunLog, monkeypatch: pytest.MonkeyPatch) -> None:
    """The row-by-row path, taken if rerun's tensor type ever differs from the batched one."""
    monkeypatch.setattr(rerun_log, "_bar_chart_rows", lambda values: None)
    events = make_samples(8, 40, seed=8)
    log_run(file_log, 8, events)
    assert_run_file(file_log, 8, events)


def test_two_runs_logged_from_two_threads_give_two_correct_files(file_log: RerunLog) -> None:
    runs = {11: make_samples(11, 400, seed=2), 12: make_samples(12, 400, seed=3)}
    start = threading.Barrier(len(runs))
    errors: list[BaseException] = []

    def worker(run_id: int) -> None:
        try:
            start.wait(timeout=10)
            file_log.run_started(run_id, "training", f"session-{run_id}")
            for e in runs[run_id]:
                file_log.sample(e)
            file_log.run_ended(run_id, "finished")
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=worker, args=(run_id,)) for run_id in runs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not errors
    assert file_log.flush(timeout_s=30)
    for run_id, events in runs.items():
        assert_run_file(file_log, run_id, events)


def test_closing_finalises_open_runs_and_ignores_later_calls(tmp_path: Path) -> None:
    log = RerunLog(tmp_path, serve=False)
    events = make_samples(4, 30, seed=4)
    # samples of a run nobody announced are kept (the run is opened for them)
    for e in events:
        log.sample(e)
    log.close()
    assert_run_file(log, 4, events)
    log.run_started(5, "game", None)
    log.sample(make_samples(5, 1, seed=5)[0])
    log.run_ended(5, "finished")
    assert not log.flush(timeout_s=1)
    assert not log.rrd_path(5).exists()


def test_samples_beyond_the_backlog_are_dropped_and_counted(tmp_path: Path) -> None:
    log = RerunLog(tmp_path, serve=False, max_pending_samples=0)
    try:
        log.run_started(6, "exploration", None)
        for e in make_samples(6, 10, seed=6):
            log.sample(e)
        log.run_ended(6, "finished")
        assert log.flush(timeout_s=10)
        assert log.dropped_samples == 10
        assert [r.recording_id for r in RrdReader(log.rrd_path(6)).recordings()] == [recording_id(6)]
    finally:
        log.close()


def read_relayed_run(grpc_url: str, run_id: int, n_samples: int, work_dir: Path, timeout_s: float) -> dict[int, float]:
    """Connect rerun's own client (``rerun <url> --save``) to the gRPC server and return the
    fx series of run ``run_id`` once it arrived whole (or what arrived within ``timeout_s``)."""
    args = [str(rerun_binary()), grpc_url, "--save", "/dev/stdout", "--bind", "127.0.0.1", "--port", str(free_port())]
    env = {**os.environ, "BROWSER": "true", "RUST_LOG": "off"}
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    received: queue.Queue[bytes] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        while block := os.read(proc.stdout.fileno(), 1 << 16):
            received.put(block)
        received.put(b"")

    threading.Thread(target=pump, daemon=True).start()
    relay = work_dir / "relay.rrd"
    data = b""
    fx: dict[int, float] = {}
    deadline = time.monotonic() + timeout_s
    try:
        while len(fx) < n_samples:
            try:
                block = received.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if not block:
                break
            data += block
            relay.write_bytes(data)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a stream has no footer
                try:
                    stores = [r for r in RrdReader(relay).recordings() if r.recording_id == recording_id(run_id)]
                    if stores:
                        fx = scalar_series(read_entities(relay, stores[0]), FORCE_X)
                except (ValueError, OSError, KeyError):
                    continue  # a message cut in half: wait for the rest
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return fx


def test_served_viewer_answers_and_runs_stream_live_over_grpc(tmp_path: Path) -> None:
    grpc_port, web_port = free_port(), free_port()
    log = RerunLog(tmp_path, grpc_port=grpc_port, web_port=web_port)
    try:
        assert log.grpc_url == f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        assert log.viewer_base == f"http://127.0.0.1:{web_port}"
        assert log.viewer_url is not None
        parts = urlsplit(log.viewer_url)
        assert parts.netloc == f"127.0.0.1:{web_port}"
        assert parse_qs(parts.query) == {"url": [log.grpc_url]}
        if os.path.exists("/proc/net/tcp"):
            assert listening_addresses(grpc_port) == {"127.0.0.1"}
            assert listening_addresses(web_port) == {"127.0.0.1"}
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=5) as response:
            assert response.status == 200
            page = response.read().decode()
        assert "rerun" in page.lower()
        # the viewer's page may call the gRPC server from its origin (a CORS preflight)
        preflight = urllib.request.Request(
            f"http://127.0.0.1:{grpc_port}/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages",
            method="OPTIONS",
            headers={
                "Origin": log.viewer_base,
                "Access-Control-Request-Method": "POST",
                "Access-Control-Request-Headers": "content-type,x-grpc-web",
            },
        )
        with urllib.request.urlopen(preflight, timeout=5) as response:
            assert response.headers["access-control-allow-origin"] == log.viewer_base

        events = make_samples(21, 60, seed=7)
        log.run_started(21, "exploration", "session-live")
        for e in events:
            log.sample(e)
        log.run_ended(21, "finished")
        assert log.flush(timeout_s=20)
        assert_run_file(log, 21, events)
        relayed = read_relayed_run(log.grpc_url, 21, len(events), tmp_path, timeout_s=20)
        assert relayed == {e.global_sample: e.force[0] for e in events}
    finally:
        log.close()
    # closed: both ports are free again
    for port in (grpc_port, web_port):
        assert_nothing_listens(port)


@pytest.mark.parametrize("taken", ["grpc", "web"])
def test_a_taken_port_raises(tmp_path: Path, taken: str) -> None:
    with socket.socket() as squatter:
        squatter.bind(("127.0.0.1", 0))
        squatter.listen()
        busy = int(squatter.getsockname()[1])
        other = free_port()
        grpc_port, web_port = (busy, other) if taken == "grpc" else (other, busy)
        with pytest.raises(RerunPortInUseError) as raised:
            RerunLog(tmp_path, grpc_port=grpc_port, web_port=web_port)
        assert raised.value.port == busy
        assert str(busy) in str(raised.value)
    # the half-started server (web port taken) was stopped: its port is free again
    assert_nothing_listens(other)
