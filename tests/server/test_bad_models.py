"""Models that are not what they say: a training run's file changed after it was recorded, a
model of another format version, a file that is not a model. Each gets a clear 4xx, records
nothing, and the session plays on with a good model."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from jenga_core.experiments.train import MODEL_ARTIFACTS
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.settings import Settings

SHIPPED = Path(__file__).resolve().parents[2] / "data" / "models" / "hma-default"
WAIT_S = 240.0


def _training_run(store: TrialStore, folder: Path, spoil: str | None = None) -> int:
    """A finished training run listing the shipped model's files copied to ``folder``; ``spoil``
    ("manifest-version", "npz-garbage") changes a file before it is recorded."""
    shutil.copytree(SHIPPED, folder)
    if spoil == "manifest-version":
        manifest = json.loads((folder / "manifest.json").read_text())
        (folder / "manifest.json").write_text(json.dumps({**manifest, "version": 99}))
    elif spoil == "npz-garbage":
        (folder / "dynamics.npz").write_bytes(b"PK\x03\x04 not a zip at all")
    run = store.open_run(db.RunKind.TRAINING, {"spoil": spoil}, seed=0)
    for kind, name in MODEL_ARTIFACTS:
        store.add_model_artifact(run, kind, folder / name, {"samples": 1000})
    store.close_run(run, db.RunStatus.FINISHED)
    return run


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, FastAPI, Path]]:
    data = tmp_path_factory.mktemp("bad-models")
    app = create_app(Settings(data_dir=data, viewers=False))
    with TestClient(app) as client:
        yield client, app, data


@pytest.mark.parametrize(
    ("spoil", "why"),
    [
        ("changed-after", "changed since it was recorded"),
        ("manifest-version", "version 99"),
        ("npz-garbage", "dynamics.npz"),
    ],
)
def test_a_bad_model_is_refused_clearly_and_the_session_plays_on(
    lab: tuple[TestClient, FastAPI, Path], spoil: str, why: str
) -> None:
    client, app, data = lab
    store: TrialStore = app.state.store
    folder = data / "models" / spoil
    run = _training_run(store, folder, None if spoil == "changed-after" else spoil)
    if spoil == "changed-after":
        (folder / "dynamics.npz").write_bytes((folder / "dynamics.npz").read_bytes()[:-10])
    sid = client.post("/api/v1/sessions", json={"kind": "sim", "seed": 1}).json()["id"]
    app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
    games_before = len(store.list_runs(kind=db.RunKind.GAME, limit=500))
    body = {"session_id": sid, "towers": 1, "max_pushes": 1, "expected_max": False}
    bad = client.post("/api/v1/jobs/games", json={**body, "model": str(run)})
    assert 400 <= bad.status_code < 500 and why in bad.json()["detail"], bad.text
    assert len(store.list_runs(kind=db.RunKind.GAME, limit=500)) == games_before  # nothing recorded
    good = client.post("/api/v1/jobs/games", json={**body, "model": "shipped"})
    assert good.status_code == 202, good.text
    assert app.state.jobs.get(good.json()["id"]).ended.wait(WAIT_S)
    assert client.get(f"/api/v1/jobs/{good.json()['id']}").json()["status"] == "finished"
    client.delete(f"/api/v1/sessions/{sid}")
