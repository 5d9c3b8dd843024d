"""Sessions and jobs over REST: a session's worker runs explorations and games, training runs on
the job pool; 202 with the run id, progress, the event stream, cancel, and clear 4xx answers."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from jenga_core.sim.tower import TowerSim
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.settings import Settings

WAIT_S = 240.0


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, FastAPI]]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("lab"), viewers=False)
    app = create_app(settings)
    with TestClient(app) as client:
        yield client, app


def _session(client: TestClient, app: FastAPI, kind: str = "sim", seed: int = 0) -> int:
    r = client.post("/api/v1/sessions", json={"kind": kind, "seed": seed})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
    return int(sid)


def _wait(app: FastAPI, job_id: int) -> dict[str, Any]:
    assert app.state.jobs.get(job_id).ended.wait(WAIT_S), f"job {job_id} did not end"
    job: dict[str, Any] = app.state.jobs.get(job_id).view()
    return job


def _events(client: TestClient, job_id: int, **params: Any) -> list[tuple[str, dict[str, Any]]]:
    out: list[tuple[str, dict[str, Any]]] = []
    with client.stream("GET", f"/api/v1/jobs/{job_id}/events", params=params) as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        kind = None
        for line in r.iter_lines():
            if line.startswith("event:"):
                kind = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and kind is not None:
                out.append((kind, json.loads(line.split(":", 1)[1])))
    return out


def _store(app: FastAPI) -> TrialStore:
    store: TrialStore = app.state.store
    return store


def test_a_session_is_created_listed_and_shown(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app, seed=3)
    one = client.get(f"/api/v1/sessions/{sid}").json()
    assert one["status"] == "idle" and one["kind"] == "sim" and one["seed"] == 3
    assert one["tower"]["layers"] == 18 and one["tower"]["blocks"] == 54
    assert sid in [s["id"] for s in client.get("/api/v1/sessions").json()]
    live = client.get(f"/api/v1/sessions/{sid}/live").json()
    assert live["job_id"] is None and live["belief"] is None


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ({"kind": "quantum"}, "kind"),
        ({"seed": -1}, "seed"),
        ({"seed": 2**40}, "seed"),
        ({"colour": "red"}, "colour"),
        ({"seed": True}, "seed"),  # JSON's true is no number, whatever pydantic would make of it
    ],
)
def test_bad_session_requests_say_what_is_wrong(
    lab: tuple[TestClient, FastAPI], body: dict[str, Any], where: str
) -> None:
    client, _ = lab
    r = client.post("/api/v1/sessions", json=body)
    assert r.status_code == 422
    assert where in json.dumps(r.json()["detail"])


def test_malformed_json_and_unknown_ids_are_4xx(lab: tuple[TestClient, FastAPI]) -> None:
    client, _ = lab
    r = client.post("/api/v1/sessions", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["detail"].startswith("the request body is not JSON")
    assert [e["type"] for e in r.json()["errors"]] == ["json_invalid"]
    assert client.get("/api/v1/sessions/999").json()["detail"] == "no session 999"
    assert client.get("/api/v1/sessions/999").status_code == 404
    assert client.get("/api/v1/jobs/999").status_code == 404
    assert client.post("/api/v1/jobs/999/cancel").status_code == 404
    r = client.post("/api/v1/jobs/explorations", json={"session_id": 999})
    assert r.status_code == 404 and "no session 999" in r.text
    r = client.post("/api/v1/jobs/explorations", json={"session_id": 1, "towers": 0})
    assert r.status_code == 422 and "towers" in r.text
    for body in ({"session_id": 1, "max_pushes": True}, {"session_id": 1, "expected_max": 1}):
        r = client.post("/api/v1/jobs/games", json=body)
        assert r.status_code == 422, (body, r.text)


def test_every_error_answer_has_the_one_documented_shape(lab: tuple[TestClient, FastAPI]) -> None:
    client, _ = lab
    answers = [
        client.post("/api/v1/jobs/explorations", json={"session_id": 1, "towers": 0}),  # 422: a field
        client.post("/api/v1/sessions", content=b"[1,", headers={"content-type": "application/json"}),  # 422
        client.get("/api/v1/jobs/999"),  # 404 of the lab
        client.get("/api/v1/no-such-thing"),  # 404 of the router
        client.delete("/api/v1/jobs"),  # 405
    ]
    for r in answers:
        assert 400 <= r.status_code < 500 and set(r.json()) == {"detail", "errors"}, r.text
        assert isinstance(r.json()["detail"], str) and r.json()["detail"]
    field = answers[0].json()
    assert field["detail"] == "towers: Input should be greater than or equal to 1"
    assert field["errors"] == [
        {"loc": ["body", "towers"], "msg": "Input should be greater than or equal to 1", "type": "greater_than_equal"}
    ]
    spec = client.get("/openapi.json").json()
    assert "HTTPValidationError" not in spec["components"]["schemas"]
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            for status, answer in op["responses"].items():
                if status.startswith("4"):
                    ref = answer["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/ErrorOut"), (method, path, status)
            if op.get("parameters") or op.get("requestBody"):
                assert "422" in op["responses"], (method, path)


def test_created_and_started_answers_say_where_and_a_finished_job_is_not_cancelled(
    lab: tuple[TestClient, FastAPI],
) -> None:
    client, app = lab
    created = client.post("/api/v1/sessions", json={"kind": "sim", "seed": 4})
    assert created.status_code == 201 and created.headers["location"] == f"/api/v1/sessions/{created.json()['id']}"
    sid = created.json()["id"]
    app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
    r = client.post("/api/v1/jobs/games", json={"session_id": sid, "max_pushes": 1, "expected_max": False})
    assert r.status_code == 202 and r.headers["location"] == f"/api/v1/jobs/{r.json()['id']}"
    job = _wait(app, r.json()["id"])
    followed = client.get(r.headers["location"]).json()
    assert followed["kind"] == "game" == client.get(f"/api/v1/runs/{job['run_id']}").json()["kind"], "one word for both"
    late = client.post(f"/api/v1/jobs/{job['id']}/cancel")
    assert late.status_code == 409 and f"job {job['id']} has ended" in late.json()["detail"]
    assert client.get(f"/api/v1/jobs/{job['id']}").json()["status"] == job["status"], "left as it was"
    reset = client.post(f"/api/v1/sessions/{sid}/reset")
    assert reset.status_code == 202 and reset.headers["location"] == f"/api/v1/sessions/{sid}"


def test_an_exploration_job_records_a_run_and_streams_its_samples(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app)
    runs_before = len(_store(app).list_runs(limit=1000))
    r = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 1, "seed": 5, "max_pushes": 2})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["run_id"] is not None and job["session_id"] == sid and job["kind"] == "exploration"
    # one queue per session: a second job is refused while the first runs, and records nothing
    busy = client.post("/api/v1/jobs/explorations", json={"session_id": sid})
    assert busy.status_code == 409 and f"busy with job {job['id']}" in busy.json()["detail"]
    assert client.post(f"/api/v1/sessions/{sid}/reset").status_code == 409
    assert len(_store(app).list_runs(limit=1000)) == runs_before + 1
    done = _wait(app, job["id"])
    assert done["status"] == "finished", done["error"]
    assert done["progress"] == {"done": 1, "total": 1, "unit": "tower", "phase": "tower 1 of 1, push 2", "eta_s": None}
    assert done["result"]["pushes"] == 2
    run = client.get(f"/api/v1/runs/{job['run_id']}").json()
    assert run["status"] == "finished" and run["kind"] == "exploration"
    samples = _store(app).count_samples(job["run_id"])
    assert samples == done["result"]["samples"] > 0
    events = _events(client, job["id"])
    kinds = [k for k, _ in events]
    assert kinds[0] == "status" and kinds[-1] == "end" and "tower" in kinds
    phases = {d["phase"]: d for k, d in reversed(events) if k == "progress" and d["phase"]}  # each one's first
    assert sorted(phases) == ["tower 1 of 1, push 1", "tower 1 of 1, push 2"]
    assert phases["tower 1 of 1, push 1"]["eta_s"] is None, "nothing done yet: no estimate"
    assert phases["tower 1 of 1, push 2"]["eta_s"] > 0, "half the pushes done: an estimate"
    sampled = [d for k, d in events if k == "sample"]
    # a step is streamed before it is taken: every recorded sample, plus at most one per push
    assert samples <= len(sampled) <= samples + 2
    # exploration infers nothing itself: the belief shown is the shipped model watching
    assert all(d["belief_source"] == "watching model" for d in sampled)
    assert all(abs(sum(d["belief"].values()) - 1) < 1e-6 for d in sampled)
    assert events[-1][1]["status"] == "finished"
    assert client.get(f"/api/v1/sessions/{sid}").json()["status"] == "idle"
    # resuming after the end event gives nothing more, and the stream closes
    assert _events(client, job["id"], after=len(events) - 1) == []


def test_cancel_stops_a_job_and_leaves_a_consistent_cancelled_run(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app)
    job = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 3, "seed": 6}).json()
    with client.stream("GET", f"/api/v1/jobs/{job['id']}/events") as r:
        for line in r.iter_lines():
            if line.startswith("event: sample"):
                break
    assert client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 202
    done = _wait(app, job["id"])
    assert done["status"] == "cancelled"
    run = _store(app).get_run(job["run_id"])
    assert run.status.value == "cancelled"
    # everything recorded belongs to whole pushes: every push has its samples
    page = client.get(f"/api/v1/runs/{job['run_id']}/samples", params={"limit": 10_000}).json()
    assert len(page["push_id"]) == _store(app).count_samples(job["run_id"])
    # the session takes the next job
    again = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 1, "max_pushes": 1})
    assert again.status_code == 202
    assert _wait(app, again.json()["id"])["status"] == "finished"


def test_games_on_a_robot_session_record_beliefs_and_scores(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app, kind="robot", seed=1)
    body = {"session_id": sid, "model": "shipped", "towers": 1, "seed": 1000, "max_pushes": 2, "expected_max": False}
    job = client.post("/api/v1/jobs/games", json=body)
    assert job.status_code == 202, job.text
    done = _wait(app, job.json()["id"])
    assert done["status"] == "finished", done["error"]
    assert len(done["result"]["scores"]) == 1
    run = client.get(f"/api/v1/runs/{done['run_id']}").json()
    assert run["kind"] == "game" and run["session"] == "robot" and run["params"]["observation_noise"] is True
    beliefs = [d["belief"] for k, d in _events(client, done["id"]) if k == "sample"]
    assert beliefs and all(b is None or abs(sum(b.values()) - 1) < 1e-6 for b in beliefs)
    assert any(b is not None and set(b) == {"no block", "no move", "easy move", "hard move"} for b in beliefs)


def test_games_with_an_unknown_model_are_refused_without_a_run(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app)
    before = len(_store(app).list_runs(limit=1000))
    r = client.post("/api/v1/jobs/games", json={"session_id": sid, "model": "123456"})
    assert r.status_code == 400 and r.json()["detail"] == "no run with id 123456"
    r = client.post("/api/v1/jobs/games", json={"session_id": sid, "model": "../../etc"})
    assert r.status_code == 422
    assert len(_store(app).list_runs(limit=1000)) == before
    assert client.get(f"/api/v1/sessions/{sid}").json()["status"] == "idle"


def test_the_oracle_plays_a_sim_session_labelled_as_the_oracle(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app)
    body = {"session_id": sid, "model": "oracle", "towers": 1, "max_pushes": 2, "expected_max": False}
    job = client.post("/api/v1/jobs/games", json=body)
    assert job.status_code == 202, job.text
    done = _wait(app, job.json()["id"])
    assert done["status"] == "finished", done["error"]
    assert done["result"]["scores"] == [2.0]
    run = client.get(f"/api/v1/runs/{done['run_id']}").json()
    assert run["params"]["player"] == "oracle" and run["params"]["model"] == "oracle"
    robot = _session(client, app, kind="robot", seed=1)
    refused = client.post("/api/v1/jobs/games", json={**body, "session_id": robot})
    assert refused.status_code == 400 and "sim session" in refused.json()["detail"]
    for opened in (sid, robot):  # the module's lab holds a bounded number of sessions
        assert client.delete(f"/api/v1/sessions/{opened}").status_code in (200, 204)


def test_training_runs_on_stored_explorations_and_lists_its_model(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    bad = client.post("/api/v1/jobs/trainings", json={"exploration_runs": [987654]})
    assert bad.status_code == 400 and "987654" in bad.json()["detail"]
    sid = _session(client, app)
    explore = client.post(
        "/api/v1/jobs/explorations", json={"session_id": sid, "towers": 1, "seed": 7, "max_pushes": 3}
    )
    run_id = _wait(app, explore.json()["id"])["run_id"]
    r = client.post("/api/v1/jobs/trainings", json={"exploration_runs": [run_id], "iterations": 200, "seed": 0})
    assert r.status_code == 202, r.text
    done = _wait(app, r.json()["id"])
    assert done["status"] == "finished", done["error"]
    assert done["progress"]["done"] == done["progress"]["total"] == 100
    artifacts = {a["kind"]: a for a in client.get(f"/api/v1/runs/{done['run_id']}/artifacts").json()}
    assert {"hma/concepts", "hma/dynamics", "hma/manifest", "figure/fig3"} <= set(artifacts)
    clusters = client.get(f"/api/v1/runs/{done['run_id']}/artifacts/{artifacts['figure/fig3']['id']}")
    assert clusters.headers["content-type"] == "image/png" and clusters.content.startswith(b"\x89PNG")
    assert done["progress"]["phase"] == "drawing the concepts (Fig. 3)"
    assert done["result"]["samples"] == _store(app).count_samples(run_id)


def test_closing_a_session_cancels_its_job(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    sid = _session(client, app)
    job = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 5}).json()
    assert client.delete(f"/api/v1/sessions/{sid}").status_code == 204
    assert _wait(app, job["id"])["status"] == "cancelled"
    assert client.get(f"/api/v1/sessions/{sid}").json()["status"] == "closed"
    r = client.post("/api/v1/jobs/explorations", json={"session_id": sid})
    assert r.status_code == 409 and "closed" in r.json()["detail"]


def test_the_lab_tells_its_concepts(lab: tuple[TestClient, FastAPI], tmp_path: Path) -> None:
    client, _ = lab
    doc = client.get("/api/v1/lab").json()
    assert doc["concepts"] == ["no block", "no move", "easy move", "hard move"]
    assert doc["viser_url"] is None and doc["database"] == "sqlite"


def test_a_run_recorded_without_viewers_has_no_recording(lab: tuple[TestClient, FastAPI]) -> None:
    client, app = lab
    run = _store(app).list_runs(limit=1)[0]
    r = client.get(f"/api/v1/runs/{run.id}/recording.rrd")
    assert r.status_code == 404 and "no rerun recording" in r.json()["detail"]


def test_an_evaluation_job_records_the_curve_and_its_figures(lab: tuple[TestClient, FastAPI]) -> None:
    """The learning curve as a REST job (the ci preset, HMA only, one attempt): its run holds
    the curve's points, the CSV, the curve's PNG and Figs. 3 to 6, served as images."""
    client, app = lab
    bad = client.post("/api/v1/jobs/evaluations", json={"preset": "ci", "methods": ["chess"]})
    assert bad.status_code == 422
    r = client.post("/api/v1/jobs/evaluations", json={"preset": "ci", "methods": ["hma"], "attempts": 1, "workers": 1})
    assert r.status_code == 202, r.text
    done = _wait(app, r.json()["id"])
    assert done["status"] == "finished", done["error"]
    run_id = done["run_id"]
    points = client.get(f"/api/v1/runs/{run_id}/metrics/score/hma").json()["points"]
    assert [p["step"] for p in points] == [10, 30, 100]
    arts = {a["kind"]: a for a in client.get(f"/api/v1/runs/{run_id}/artifacts").json()}
    figures = {f"evaluation/{n}" for n in ("png", "fig3", "fig4a", "fig4b", "fig5", "fig6")}
    assert figures <= set(arts) and arts["evaluation/csv"]["media_type"] == "text/csv"
    for kind in figures:
        assert arts[kind]["media_type"] == "image/png"
        png = client.get(f"/api/v1/runs/{run_id}/artifacts/{arts[kind]['id']}")
        assert png.status_code == 200 and png.content.startswith(b"\x89PNG"), kind


def test_an_unstable_simulation_fails_its_run_keeps_its_data_and_the_session_resets(
    lab: tuple[TestClient, FastAPI],
) -> None:
    client, app = lab
    sid = _session(client, app, seed=11)
    session = app.state.sessions.get(sid)
    attach = session.attach

    def attach_and_break(sim: TowerSim) -> None:  # the physics blows up 1.5 s into the tower
        steps = 0

        def corrupt(s: TowerSim) -> None:
            nonlocal steps
            steps += 1
            if steps == 750:
                s.data.qvel[0] = float("nan")

        sim.watch(corrupt)
        attach(sim)

    session.attach = attach_and_break
    try:
        r = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 1, "seed": 5})
        done = _wait(app, r.json()["id"])
    finally:
        session.attach = attach
    assert done["status"] == "failed" and "SimulationUnstable" in done["error"] and "unstable at t" in done["error"]
    run = client.get(f"/api/v1/runs/{done['run_id']}").json()
    assert run["status"] == "failed" and "unstable" in run["error"]
    assert _store(app).count_samples(done["run_id"]) > 0  # what came before is kept
    assert client.post(f"/api/v1/sessions/{sid}/reset").status_code == 202
    again = client.post("/api/v1/jobs/explorations", json={"session_id": sid, "towers": 1, "seed": 5, "max_pushes": 2})
    assert _wait(app, again.json()["id"])["status"] == "finished"
