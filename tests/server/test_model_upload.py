"""Uploading a trained model: a zip of its three files is checked and recorded as a training
run that games can play; anything else is refused clearly (not a zip, extra or missing files,
a path outside the folder, a pickle inside the npz, too large) and leaves nothing behind."""

from __future__ import annotations

import io
import pickle
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.api.routes.models import MAX_UPLOAD_BYTES, NAMES
from server.app import create_app
from server.settings import Settings

SHIPPED = Path(__file__).resolve().parents[2] / "data" / "models" / "hma-default"
ZIP = {"Content-Type": "application/zip"}


def _zip(files: dict[str, bytes]) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
    return out.getvalue()


def _shipped() -> dict[str, bytes]:
    """The shipped model's three files (its folder may hold more: a tower belief)."""
    return {name: (SHIPPED / name).read_bytes() for name in sorted(NAMES)}


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, FastAPI, Path]]:
    data = tmp_path_factory.mktemp("uploads")
    app = create_app(Settings(data_dir=data, viewers=False))
    with TestClient(app) as client:
        yield client, app, data


def test_a_model_zip_is_taken_recorded_and_playable(lab: tuple[TestClient, FastAPI, Path]) -> None:
    client, app, _ = lab
    r = client.post("/api/v1/models", content=_zip(_shipped()), headers=ZIP)
    assert r.status_code == 201, r.text
    taken = r.json()
    assert len(taken["sha256"]) == 64 and "no move" in taken["concepts"]
    run = client.get(f"/api/v1/runs/{taken['run_id']}").json()
    assert run["kind"] == "training" and run["status"] == "finished" and run["params"]["source"] == "upload"
    kinds = {a["kind"] for a in client.get(f"/api/v1/runs/{taken['run_id']}/artifacts").json()}
    assert kinds == {"hma/concepts", "hma/dynamics", "hma/manifest"}
    sid = client.post("/api/v1/sessions", json={"kind": "sim", "seed": 0}).json()["id"]
    body = {"session_id": sid, "model": str(taken["run_id"]), "towers": 1, "max_pushes": 1, "expected_max": False}
    games = client.post("/api/v1/jobs/games", json=body)
    assert games.status_code == 202, games.text
    assert app.state.jobs.get(games.json()["id"]).ended.wait(240)
    assert client.get(f"/api/v1/jobs/{games.json()['id']}").json()["status"] == "finished"


def _pickled_npz() -> bytes:
    out = io.BytesIO()
    np.savez(out, weights=np.array([{"boom": 1}], dtype=object))  # an object array: a pickle inside
    return out.getvalue()


@pytest.mark.parametrize(
    ("body", "headers", "status", "why"),
    [
        (b"not a zip", ZIP, 400, "not a zip"),
        (_zip({"concepts.json": b"{}"}), ZIP, 400, "exactly"),
        (_zip({**_shipped(), "extra.py": b"import os"}), ZIP, 400, "exactly"),
        (_zip({"../concepts.json": b"{}", "dynamics.npz": b"", "manifest.json": b"{}"}), ZIP, 400, "exactly"),
        (_zip({**_shipped(), "dynamics.npz": _pickled_npz()}), ZIP, 400, "not a model"),
        (_zip({**_shipped(), "manifest.json": pickle.dumps({"format": "jenga-hma"})}), ZIP, 400, "not a model"),
        (_zip(_shipped()), {"Content-Type": "application/octet-stream"}, 415, "application/zip"),
        (b"0" * (MAX_UPLOAD_BYTES + 1), ZIP, 413, "at most"),
        (_zip({**_shipped(), "dynamics.npz": b"\0" * (17 * 2**20)}), ZIP, 413, "unpacks"),
    ],
)
def test_anything_else_is_refused_and_leaves_nothing(
    lab: tuple[TestClient, FastAPI, Path], body: bytes, headers: dict[str, str], status: int, why: str
) -> None:
    client, app, data = lab
    before = len(app.state.store.list_runs(limit=500))
    folders = set((data / "models").glob("*"))
    r = client.post("/api/v1/models", content=body, headers=headers)
    assert r.status_code == status and why in r.json()["detail"], r.text
    assert len(app.state.store.list_runs(limit=500)) == before
    assert set((data / "models").glob("*")) == folders  # no staging folder left
