"""The runs API over a trial database: filters, order, paging, one run, metrics, artifacts, errors."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from jenga_core.bench.store import synthetic_push
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.settings import Settings


@pytest.fixture
def client(tmp_path: Path) -> Iterator[tuple[TestClient, dict[str, int]]]:
    settings = Settings(data_dir=tmp_path, viewers=False)
    store = TrialStore.open(settings.database)
    ids: dict[str, int] = {}
    ids["explore"] = store.open_run(db.RunKind.EXPLORATION, {"towers": 2}, seed=1)
    tower = store.add_tower(ids["explore"], TowerSpec.sample(0))
    store.append_push(ids["explore"], tower, 0, synthetic_push(np.random.default_rng(0), 5))
    store.close_run(ids["explore"], db.RunStatus.FINISHED)
    ids["train"] = store.open_run(db.RunKind.TRAINING, {"samples": 100}, seed=0)
    for step, value in enumerate([-50.0, -20.0, -10.0]):
        store.log_metric(ids["train"], "elbo", value, step, db.StepKind.ITERATION)
    model = tmp_path / "dynamics.npz"
    model.write_bytes(b"weights")
    store.add_model_artifact(ids["train"], "hma/dynamics", model, {"samples": 100})
    figure = tmp_path / "fig3_concepts.png"
    figure.write_bytes(b"\x89PNG\r\n\x1a\n")
    store.add_model_artifact(ids["train"], "figure/fig3", figure, {"samples": 100})
    store.close_run(ids["train"], db.RunStatus.FINISHED)
    ids["failed"] = store.open_run(db.RunKind.TRAINING, {"samples": 200}, seed=0)
    store.close_run(ids["failed"], db.RunStatus.FAILED, "ValueError: no data")
    store.close()
    with TestClient(create_app(settings)) as c:
        yield c, ids


def test_runs_are_listed_newest_first_and_filtered(client: tuple[TestClient, dict[str, int]]) -> None:
    c, ids = client
    page = c.get("/api/v1/runs").json()
    assert [r["id"] for r in page["runs"]] == [ids["failed"], ids["train"], ids["explore"]]
    oldest = c.get("/api/v1/runs", params={"order": "oldest", "limit": 2}).json()
    assert [r["id"] for r in oldest["runs"]] == [ids["explore"], ids["train"]]
    assert [r["id"] for r in c.get("/api/v1/runs", params={"offset": 2}).json()["runs"]] == [ids["explore"]]
    training = c.get("/api/v1/runs", params={"kind": "training", "status": "finished"}).json()["runs"]
    assert [r["id"] for r in training] == [ids["train"]]
    by_param = c.get("/api/v1/runs", params={"param": "samples=200"}).json()["runs"]
    assert [r["id"] for r in by_param] == [ids["failed"]] and by_param[0]["error"] == "ValueError: no data"


def test_one_run_its_metrics_and_artifacts(client: tuple[TestClient, dict[str, int]]) -> None:
    c, ids = client
    run = c.get(f"/api/v1/runs/{ids['train']}").json()
    assert run["kind"] == "training" and run["params"] == {"samples": 100} and run["seed"] == 0
    elbo = c.get(f"/api/v1/runs/{ids['train']}/metrics/elbo").json()
    assert [p["value"] for p in elbo["points"]] == [-50.0, -20.0, -10.0]
    art, fig = c.get(f"/api/v1/runs/{ids['train']}/artifacts").json()
    assert art["kind"] == "hma/dynamics" and len(art["sha256"]) == 64 and "path" not in art
    assert (art["media_type"], fig["media_type"]) == ("application/octet-stream", "image/png")
    served = c.get(f"/api/v1/runs/{ids['train']}/artifacts/{fig['id']}")
    assert served.headers["content-type"] == "image/png" and served.content.startswith(b"\x89PNG")


def test_bad_requests_get_a_4xx_that_says_what_was_wrong(client: tuple[TestClient, dict[str, int]]) -> None:
    c, _ = client
    missing = c.get("/api/v1/runs/999")
    assert missing.status_code == 404 and "999" in missing.json()["detail"]
    assert c.get("/api/v1/runs/999/metrics/elbo").status_code == 404
    assert c.get("/api/v1/runs/999/artifacts").status_code == 404
    assert c.get("/api/v1/runs", params={"kind": "party"}).status_code == 422
    assert c.get("/api/v1/runs", params={"limit": 0}).status_code == 422
    bad_param = c.get("/api/v1/runs", params={"param": "nokey"})
    (why,) = bad_param.json()["errors"]  # the 422's field: where, and the pattern it must match
    assert bad_param.status_code == 422 and why["loc"] == ["query", "param", 0] and "^[^=]+=" in why["msg"]
    assert bad_param.json()["detail"].startswith("param.0: ")
    assert c.get("/docs").status_code == 200
    assert c.get("/openapi.json").json()["info"]["title"] == "Jenga Lab"


def test_samples_are_paged_as_named_columns(client: tuple[TestClient, dict[str, int]]) -> None:
    c, ids = client
    page = c.get(f"/api/v1/runs/{ids['explore']}/samples", params={"offset": 1, "limit": 3}).json()
    assert page["step"] == [1, 2, 3]
    assert page["state_fields"][0] == "q_x" and len(page["state"][0]) == 9 and len(page["action"][0]) == 3
    assert c.get(f"/api/v1/runs/{ids['explore']}/samples", params={"offset": 5}).json()["step"] == []
    assert c.get(f"/api/v1/runs/{ids['explore']}/extractions").json() == []
    assert c.get("/api/v1/runs/999/samples").status_code == 404


def test_a_run_is_deleted_with_what_it_recorded_but_not_while_running(
    client: tuple[TestClient, dict[str, int]], tmp_path: Path
) -> None:
    c, ids = client
    assert c.delete(f"/api/v1/runs/{ids['explore']}").status_code == 204
    assert c.get(f"/api/v1/runs/{ids['explore']}").status_code == 404
    assert c.delete(f"/api/v1/runs/{ids['explore']}").status_code == 404
    store = TrialStore.open(Settings(data_dir=tmp_path).database)
    with store.engine.connect() as conn:
        for table in (db.Sample, db.Push, db.Tower, db.Param):
            left = conn.execute(select(func.count()).select_from(table).where(table.run_id == ids["explore"]))
            assert left.scalar_one() == 0, table.__tablename__
    running = store.open_run(db.RunKind.GAME, {})
    refused = c.delete(f"/api/v1/runs/{running}")
    assert refused.status_code == 409 and "running" in refused.json()["detail"]
    assert c.get("/api/v1/runs").json()["runs"][0]["id"] == running
