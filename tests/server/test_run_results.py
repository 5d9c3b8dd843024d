"""What a run found outlasts the lab: a game's result read back after a restart, the runs table
sorted by a summary metric, grouped and counted, runs that others use kept from deletion, the
beliefs along each push, and a lab stopped mid-job closing its run as interrupted."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import FastAPI
from fastapi.testclient import TestClient

from jenga_core.bench.store import synthetic_push
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.serving import free_port
from server.settings import Settings

WAIT_S = 240.0


def _job(client: TestClient, app: FastAPI, path: str, body: dict[str, Any]) -> dict[str, Any]:
    r = client.post(path, json=body)
    assert r.status_code == 202, r.text
    job = app.state.jobs.get(r.json()["id"])
    assert job.ended.wait(WAIT_S)
    view: dict[str, Any] = job.view()
    return view


def test_a_game_result_is_read_back_after_the_lab_restarts(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, viewers=False)
    app = create_app(settings)
    with TestClient(app) as client:
        sid = client.post("/api/v1/sessions", json={"kind": "sim", "seed": 0}).json()["id"]
        app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
        body = {"session_id": sid, "model": "oracle", "towers": 1, "max_pushes": 2, "expected_max": False}
        done = _job(client, app, "/api/v1/jobs/games", body)
        assert done["status"] == "finished", done["error"]
    with TestClient(create_app(settings)) as client:  # a new lab over the same database
        run = client.get(f"/api/v1/runs/{done['run_id']}").json()
        assert run["result"]["scores"] == done["result"]["scores"] == [2.0]
        assert run["result"]["table1"] == done["result"]["table1"]
        assert run["summary"]["score_mean"] == 2.0 and run["summary"]["pushes"] >= 2
        listed = client.get("/api/v1/runs", params={"sort": "summary.score_mean"}).json()
        assert listed["total"] == 1 and listed["runs"][0]["summary"]["score_mean"] == 2.0
        assert listed["runs"][0]["result"] is None  # documents are read one run at a time


def _recorded(store: TrialStore) -> dict[str, int]:
    """Two explorations (seeds 1 and 2), a training on the first, a game series on it."""
    ids: dict[str, int] = {}
    for seed in (1, 2):
        run = store.open_run(db.RunKind.EXPLORATION, {"config": {"max_pushes": 8 * seed}}, seed=seed)
        tower = store.add_tower(run, TowerSpec.sample(seed))
        store.append_push(run, tower, 0, synthetic_push(np.random.default_rng(seed), 3 * seed))
        store.close_run(run, db.RunStatus.FINISHED)
        ids[f"explore{seed}"] = run
    ids["train"] = store.open_run(db.RunKind.TRAINING, {"exploration_runs": [ids["explore1"]]}, seed=1)
    store.record_result(ids["train"], {"elbo_final": -12.5})
    store.close_run(ids["train"], db.RunStatus.FINISHED)
    ids["game"] = store.open_run(db.RunKind.GAME, {"model_run": ids["train"]}, seed=1)
    tower = store.add_tower(ids["game"], TowerSpec.sample(5))
    push = store.append_push(ids["game"], tower, 0, synthetic_push(np.random.default_rng(5), 4))
    samples = store.sample_ids(push)
    store.add_beliefs(ids["game"], ["a", "b"], np.array([[0.5, 0.5], [0.2, 0.8]]), samples[:2])
    store.add_game(ids["game"], tower, 3, "all_explored")
    store.close_run(ids["game"], db.RunStatus.FINISHED)
    return ids


def test_runs_sort_group_count_and_refuse_to_lose_what_others_use(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, viewers=False)
    store = TrialStore.open(settings.database)
    ids = _recorded(store)
    store.close()
    with TestClient(create_app(settings)) as client:
        by_samples = client.get("/api/v1/runs", params={"sort": "summary.samples", "descending": "false"}).json()
        assert [r["id"] for r in by_samples["runs"]] == [ids["explore1"], ids["game"], ids["explore2"], ids["train"]]
        page = client.get("/api/v1/runs", params={"param": "config.max_pushes=16", "limit": 1}).json()
        assert page["total"] == 1 and [r["id"] for r in page["runs"]] == [ids["explore2"]]
        groups = client.get(
            "/api/v1/runs/groups", params={"by": "seed", "metric": "summary.samples", "kind": "exploration"}
        ).json()
        assert [(g["value"], g["runs"], g["mean"]) for g in groups["groups"]] == [(1, 1, 3.0), (2, 1, 6.0)]
        bad = client.get("/api/v1/runs", params={"sort": "secret"})
        assert bad.status_code == 422
        refused = client.delete(f"/api/v1/runs/{ids['train']}")
        assert refused.status_code == 409 and f"used by runs {ids['game']}" in refused.json()["detail"]
        assert client.delete(f"/api/v1/runs/{ids['train']}", params={"force": "true"}).status_code == 204
        (push,) = client.get(f"/api/v1/runs/{ids['game']}/beliefs").json()
        assert push["concepts"] == ["a", "b"] and push["steps"] == [0, 1]
        assert push["probabilities"] == [[0.5, 0.5], [0.2, 0.8]]


def test_a_lab_stopped_by_sigterm_closes_its_running_run_as_interrupted(tmp_path: Path) -> None:
    port = free_port()
    env = {**os.environ, "JENGA_DATA_DIR": str(tmp_path), "JENGA_VIEWERS": "false", "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    lab = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        import httpx  # noqa: PLC0415 - the lab's own client library

        base = f"http://127.0.0.1:{port}/api/v1"
        assert lab.stdout is not None
        # the lab's output ends if it exits: the loop is bounded by its start-up
        started = any("Application startup complete" in line for line in lab.stdout)
        assert started
        with httpx.Client(base_url=base, timeout=60) as http:
            sid = http.post("/sessions", json={"kind": "sim", "seed": 0}).json()["id"]
            job = http.post("/jobs/explorations", json={"session_id": sid, "towers": 3}).json()
            with http.stream("GET", f"/jobs/{job['id']}/events") as events:
                kind = None
                for line in events.iter_lines():
                    kind = line.split(":", 1)[1].strip() if line.startswith("event:") else kind
                    if kind == "sample" and line.startswith("data:") and json.loads(line[5:])["push"] >= 1:
                        break  # the second push has begun: the first is recorded whole
        lab.send_signal(signal.SIGTERM)
        # uvicorn shuts the lab down, then re-raises the signal it caught
        assert lab.wait(timeout=120) in (0, -signal.SIGTERM)
    finally:
        if lab.poll() is None:
            lab.kill()
    store = TrialStore.open(f"sqlite:///{tmp_path / 'jenga.db'}", recover=False)
    run = store.get_run(job["run_id"])
    assert run.status == db.RunStatus.INTERRUPTED and run.error == "the lab stopped"
    assert run.summary.get("samples", 0) > 0  # what it recorded is kept
    store.close()
