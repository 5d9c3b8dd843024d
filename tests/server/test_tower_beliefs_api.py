"""Games that choose their blocks by the tower belief, over REST: ``POST /jobs/games`` with
``choice: belief`` plays a short game whose belief before the first push and after each one is
recorded (``GET /runs/{id}/tower-beliefs``) and colours the session's tower in the live viser
view; a model without a tower belief, and weights that cannot apply, are refused in the one
error shape and record nothing."""

from __future__ import annotations

import io
import math
import shutil
import zipfile
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from viser import BatchedMeshHandle

from jenga_core.game.belief_choice import BeliefChoiceConfig
from jenga_core.game.tower_belief import FILE_NAME, LayerPatterns
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.live.viser_view import ViserView
from server.settings import Settings

SHIPPED = Path(__file__).resolve().parents[2] / "data" / "models" / "hma-default"
MODEL_FILES = ("concepts.json", "dynamics.npz", "manifest.json")
WAIT_S = 240.0
"""A session settles and a 2-push game runs (seconds; generous on a loaded 2-core box)."""
COLOUR_S = 10.0
"""The viser view draws a belief it was handed (its publisher's next turn)."""
PUSHES = 2


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, FastAPI, ViserView]]:
    """A lab whose shipped model (a copy of the real one) has a tower belief, its hub showing
    sessions in a viser view of its own (the lab's viewers are off)."""
    data = tmp_path_factory.mktemp("belief-lab")
    model = data / "model"
    model.mkdir()
    for name in MODEL_FILES:
        shutil.copy(SHIPPED / name, model / name)
    LayerPatterns.uniform().save(model / FILE_NAME)
    app = create_app(Settings(data_dir=data, viewers=False, shipped_model=model))
    view = ViserView("127.0.0.1", 0)
    try:
        with TestClient(app) as client:
            app.state.hub.sinks.append(view)
            yield client, app, view
    finally:
        view.close()


@pytest.fixture(scope="module")
def sim(lab: tuple[TestClient, FastAPI, ViserView]) -> int:
    """A sim session of the lab, settled, for the games of this module (one at a time)."""
    client, app, _ = lab
    return _session(client, app)


def _session(client: TestClient, app: FastAPI, kind: str = "sim") -> int:
    r = client.post("/api/v1/sessions", json={"kind": kind, "seed": 0})
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
    return sid


def _game(client: TestClient, app: FastAPI, body: dict[str, Any]) -> dict[str, Any]:
    r = client.post("/api/v1/jobs/games", json=body)
    assert r.status_code == 202, r.text
    job = app.state.jobs.get(r.json()["id"])
    assert job.ended.wait(WAIT_S), "the game did not end"
    view: dict[str, Any] = job.view()
    assert view["status"] == "finished", view["error"]
    return view


def _runs(app: FastAPI) -> int:
    store: TrialStore = app.state.store
    return len(store.list_runs(limit=1000))


def test_a_belief_game_records_its_tower_belief_and_colours_the_live_tower(
    lab: tuple[TestClient, FastAPI, ViserView], sim: int
) -> None:
    client, app, view = lab
    sid = sim
    body = {"session_id": sid, "towers": 1, "max_pushes": PUSHES, "expected_max": False, "choice": "belief"}
    done = _game(client, app, {**body, "choice_config": {"info_weight": 0.5, "min_loose": 0.0}})
    run = client.get(f"/api/v1/runs/{done['run_id']}").json()
    assert run["params"]["choice"] == "belief"
    assert run["params"]["choice_config"] == asdict(BeliefChoiceConfig(info_weight=0.5, min_loose=0.0))

    rows = client.get(f"/api/v1/runs/{done['run_id']}/tower-beliefs").json()
    assert [r["pushes"] for r in rows] == list(range(PUSHES + 1)), "before the first push and after each"
    assert len({r["tower_id"] for r in rows}) == 1 and isinstance(rows[0]["tower_seed"], int)
    for r in rows:
        assert len(r["loose"]) == 3 * 18
        assert r["loose"][-3:] == [None, None, None], "nothing is believed of the untouchable top"
        assert all(0.0 <= p <= 1.0 for p in r["loose"] if p is not None)
    assert rows[0]["loose"][0] == pytest.approx(0.5), "the uniform belief before any push"
    assert rows[0]["pushed"] is None and rows[0]["pushed_end"] is None
    # each later belief names the game's push it heard last: the pushes the run recorded
    store: TrialStore = app.state.store
    (tower,) = store.tower_outcomes(done["run_id"])
    assert tower.tower_id == rows[0]["tower_id"]
    assert [(*r["pushed"], r["pushed_end"]) for r in rows[1:]] == [
        (p.layer, p.position, p.end.value) for p in tower.pushes
    ]
    assert rows[1]["loose"] != rows[0]["loose"], "the first push taught the belief something"

    # the session's tower in viser shows the last belief: each known block on the ramp
    assert view.wait_until_coloured(str(sid), len(rows), COLOUR_S)
    node = view.node_name(str(sid))
    assert node is not None
    blocks = view.server.scene.get_handle_by_name(f"{node}/blocks")
    assert isinstance(blocks, BatchedMeshHandle)
    shown = np.asarray(blocks.batched_colors).reshape(-1, 3)
    last = np.array([math.nan if p is None else p for p in rows[-1]["loose"]])
    layer, position = rows[-1]["pushed"]
    known = ~np.isnan(last)
    known[3 * layer + position] = False  # the block pushed last keeps its concept's colour
    np.testing.assert_array_equal(shown[known], view.loose_colours(last[known]))


def test_tower_beliefs_of_an_unknown_run_and_of_a_random_game(
    lab: tuple[TestClient, FastAPI, ViserView], sim: int
) -> None:
    client, app, _ = lab
    missing = client.get("/api/v1/runs/987654/tower-beliefs")
    assert missing.status_code == 404 and set(missing.json()) == {"detail", "errors"}
    assert "987654" in missing.json()["detail"]
    done = _game(client, app, {"session_id": sim, "towers": 1, "max_pushes": 1, "expected_max": False})
    assert client.get(f"/api/v1/runs/{done['run_id']}").json()["params"]["choice"] == "random"
    assert client.get(f"/api/v1/runs/{done['run_id']}/tower-beliefs").json() == []


def _zip(folder: Path) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for name in MODEL_FILES:
            z.write(folder / name, name)
    return out.getvalue()


def test_a_belief_choice_without_a_tower_belief_is_refused_and_records_nothing(
    lab: tuple[TestClient, FastAPI, ViserView], sim: int
) -> None:
    client, app, _ = lab
    sid = sim
    uploaded = client.post("/api/v1/models", content=_zip(SHIPPED), headers={"Content-Type": "application/zip"})
    assert uploaded.status_code == 201, uploaded.text
    before = _runs(app)
    body = {"session_id": sid, "model": str(uploaded.json()["run_id"]), "choice": "belief", "max_pushes": 1}
    r = client.post("/api/v1/jobs/games", json=body)
    assert r.status_code == 400 and set(r.json()) == {"detail", "errors"}, r.text
    assert "no tower belief" in r.json()["detail"] and "fit-belief" in r.json()["detail"]
    assert _runs(app) == before
    assert client.get(f"/api/v1/sessions/{sid}").json()["status"] == "idle"


@pytest.mark.parametrize(
    ("change", "status", "said"),
    [
        ({"choice": "greedy"}, 422, "choice"),
        ({"choice": "belief", "choice_config": {"min_loose": 1.5}}, 422, "min_loose"),
        ({"choice": "belief", "choice_config": {"info_weight": -1.0}}, 422, "info_weight"),
        ({"choice": "belief", "choice_config": {"min_loose": True}}, 422, "min_loose"),
        ({"choice": "belief", "choice_config": {"depth": 2}}, 422, "depth"),
        ({"choice": "belief", "model": "oracle"}, 422, "choice 'belief' needs a model"),
        ({"choice": "belief", "model": "exploration"}, 422, "choice 'belief' needs a model"),
    ],
)
def test_belief_weights_that_cannot_apply_are_refused(
    lab: tuple[TestClient, FastAPI, ViserView], sim: int, change: dict[str, Any], status: int, said: str
) -> None:
    client, app, _ = lab
    before = _runs(app)
    r = client.post("/api/v1/jobs/games", json={"session_id": sim, "max_pushes": 1, **change})
    assert r.status_code == status and set(r.json()) == {"detail", "errors"}, r.text
    assert said in r.json()["detail"]
    assert _runs(app) == before


def test_a_robot_session_chooses_its_blocks_by_the_belief_too(lab: tuple[TestClient, FastAPI, ViserView]) -> None:
    client, app, _ = lab
    sid = _session(client, app, kind="robot")
    body = {"session_id": sid, "choice": "belief", "max_pushes": 1, "expected_max": False}
    done = _game(client, app, body)
    rows = client.get(f"/api/v1/runs/{done['run_id']}/tower-beliefs").json()
    assert [r["pushes"] for r in rows] == [0, 1], "the robot's game kept the belief it chose by"
