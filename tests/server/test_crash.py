"""The server killed with SIGKILL in the middle of an exploration and a training: on restart
every sample the API had answered reads back unchanged, the finished runs' files read back,
both runs are marked interrupted, the database is intact, and a new job runs.

A real ``jenga serve`` process, killed for real; every wait is bounded and event-driven (the
server's own startup line, the jobs' event streams)."""

from __future__ import annotations

import os
import select
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from jenga_core.bench.store import synthetic_push
from jenga_core.experiments.train import MODEL_ARTIFACTS
from jenga_core.sim.tower import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore
from server.client import LabClient
from server.serving import free_port

START_S = 120.0
SHIPPED = Path(__file__).resolve().parents[2] / "data" / "models" / "hma-default"


@contextmanager
def _server(data: Path) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """``jenga serve`` on a free loopback port, once it says its startup is complete."""
    port = free_port()
    env = {**os.environ, "JENGA_DATA_DIR": str(data), "JENGA_VIEWERS": "false", "MUJOCO_GL": "egl"}
    env.pop("JENGA_TOKEN", None)
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    assert proc.stderr is not None
    seen: list[str] = []
    deadline = time.monotonic() + START_S
    try:
        while not any("Application startup complete" in line for line in seen):
            ready, _, _ = select.select([proc.stderr], [], [], max(0.0, deadline - time.monotonic()))
            line = proc.stderr.readline() if ready else ""
            assert line, f"the server did not start within {START_S:.0f} s: {''.join(seen)[-2000:]}"
            seen.append(line)
        # keep reading its log so that it never blocks on a full pipe
        threading.Thread(target=proc.stderr.read, daemon=True).start()
        yield proc, f"http://127.0.0.1:{port}"
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(30)


def _seed(database: str, models: Path) -> tuple[int, int]:
    """A finished exploration (to train on) and a finished training with its model files."""
    store = TrialStore.open(database)
    explore = store.open_run(db.RunKind.EXPLORATION, {"towers": 1}, seed=0)
    tower = store.add_tower(explore, TowerSpec.sample(0))
    rng = np.random.default_rng(0)
    for k in range(12):
        store.append_push(explore, tower, k, synthetic_push(rng, 20))
    store.close_run(explore, db.RunStatus.FINISHED)
    train = store.open_run(db.RunKind.TRAINING, {"runs": [explore]}, seed=0)
    shutil.copytree(SHIPPED, models)
    for kind, name in MODEL_ARTIFACTS:
        store.add_model_artifact(train, kind, models / name, {"runs": [explore]})
    store.close_run(train, db.RunStatus.FINISHED)
    store.close()
    return explore, train


def _samples(url: str, run_id: int) -> dict[str, Any]:
    r = httpx.get(f"{url}/api/v1/runs/{run_id}/samples", params={"limit": 10_000}, timeout=30)
    r.raise_for_status()
    page: dict[str, Any] = r.json()
    return page


def _until(lab: LabClient, job_id: int, kind: str, enough: int) -> None:
    """Follow the job's events until ``enough`` of ``kind`` have come (the job must still run)."""
    n = 0
    for event, data in lab.events(job_id, read_timeout=START_S):
        if event == kind and (kind != "progress" or data["done"] >= enough):
            n += 1
            if kind == "progress" or n >= enough:
                return
        assert event != "end", f"job {job_id} ended before {enough} {kind} events: {lab.job(job_id)}"
    raise AssertionError(f"job {job_id}'s stream closed early")


def test_sigkill_mid_exploration_and_training_loses_nothing_committed(tmp_path: Path) -> None:
    database = f"sqlite:///{(tmp_path / 'jenga.db').as_posix()}"
    explored, trained = _seed(database, tmp_path / "models" / "seeded")
    with _server(tmp_path) as (proc, url), LabClient(url) as lab:
        session = lab.create_session("sim", seed=3)
        exploring = lab.explore(session.id, towers=5, seed=3)
        training = lab.train(exploration_runs=[explored], iterations=200_000)
        assert exploring.run_id is not None and training.run_id is not None
        runs = (exploring.run_id, training.run_id)
        _until(lab, exploring.id, "sample", 60)
        _until(lab, training.id, "progress", 12)  # past the concepts, inside ADVI
        before = _samples(url, runs[0])  # what the API answered: committed
        assert len(before["step"]) >= 60
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(30)

    with sqlite3.connect(tmp_path / "jenga.db") as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    with _server(tmp_path) as (_, url), LabClient(url) as lab:
        for run_id in runs:
            assert lab.run(run_id).status == "interrupted"
        after = _samples(url, runs[0])
        n = len(before["step"])
        assert len(after["step"]) >= n  # samples lost: 0
        for key in ("push_id", "step", "time", "state", "action", "next_state"):
            assert after[key][:n] == before[key], key
        arts = httpx.get(f"{url}/api/v1/runs/{trained}/artifacts", timeout=30).json()
        assert {a["kind"] for a in arts} == {kind for kind, _ in MODEL_ARTIFACTS}
        for art in arts:  # each file checked against its SHA-256 by the server
            assert httpx.get(f"{url}/api/v1/runs/{trained}/artifacts/{art['id']}", timeout=30).status_code == 200
        # the lab goes on: a new job on a new session
        again = lab.create_session("sim", seed=4)
        done = lab.wait(lab.explore(again.id, towers=1, seed=4, max_pushes=2))
        assert done.status == "finished" and done.result is not None and done.result["samples"] > 0
