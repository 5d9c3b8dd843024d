"""The shipped learning curve: a lab imports its cell folder as an evaluation run on first start,
and the runs API shows it with its curve; a second start imports nothing more."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from fastapi.testclient import TestClient

from jenga_core.experiments.assemble import SHIPPED_COMMAND
from jenga_core.experiments.cells import Ceiling, CellDocument, CellFolder, fingerprint
from jenga_core.experiments.grid import EvaluateConfig, grid_keys
from server.app import create_app
from server.settings import Settings

CONFIG = EvaluateConfig(methods=("hma",), budgets=(10, 100), attempts=2, test_towers=1)


def _folder(root: Path) -> Path:
    fp = fingerprint(asdict(CONFIG), "4.2.0")
    folder = CellFolder(root)
    folder.claim("custom", asdict(CONFIG), fp)
    folder.write_ceiling(Ceiling((7,), (12,), (10,), fp))
    for m, b, a in grid_keys(CONFIG):
        score = (4 if b == 10 else 9) + a
        folder.write_cell(CellDocument(m, b, a, (score,), (12,), (score,), ("all_explored",), b, 9.0, 1.0, fp, "c"))
    return root


def test_a_new_lab_shows_the_shipped_curve_as_an_evaluation_run(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "lab", viewers=False, shipped_curve=_folder(tmp_path / "full"))
    for _start in range(2):
        with TestClient(create_app(settings)) as client:
            runs = client.get("/api/v1/runs", params={"kind": "evaluation"}).json()
    assert len(runs["runs"]) == 1  # imported once, not at every start
    (run,) = runs["runs"]
    assert run["params"]["command"] == SHIPPED_COMMAND and run["status"] == "finished"
    with TestClient(create_app(settings)) as client:
        metrics = client.get(f"/api/v1/runs/{run['id']}/metrics/score/hma").json()
    assert [(p["step"], p["value"]) for p in metrics["points"]] == [(10, 4.5), (100, 9.5)]
