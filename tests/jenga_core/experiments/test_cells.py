"""Cell folders: documents written whole and read back, a fingerprint that ignores which cells
run but not what computes them, a folder that refuses other science, the assembled curve that
refuses mixed or missing cells, and the scheduler that starts a cell once its pool exists."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace
from pathlib import Path

import pytest

from jenga_core import SCIENCE_VERSION
from jenga_core.experiments.assemble import SHIPPED_COMMAND, assemble, import_curve
from jenga_core.experiments.cells import (
    Ceiling,
    CellDocument,
    CellFolder,
    CellFolderError,
    config_hash,
    fingerprint,
    parse_cell,
)
from jenga_core.experiments.curve import CURVE_COLUMNS
from jenga_core.experiments.evaluate import EvaluateRequest
from jenga_core.experiments.grid import PRESETS, EvaluateConfig, cell_seed, grid_keys
from jenga_core.experiments.pool import CellPool, Task
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore

CONFIG = EvaluateConfig(methods=("hma", "mixture"), budgets=(10, 100), attempts=2, test_towers=2)
FP = fingerprint(asdict(CONFIG), "4.2.0")


def _doc(method: str, budget: int, attempt: int, scores: tuple[int, ...], fp: str = FP) -> CellDocument:
    n = len(scores)
    return CellDocument(
        method, budget, attempt, scores, (10,) * n, scores, ("all_explored",) * n, budget, 60.0, 5.0, fp, "abc"
    )


def test_the_fingerprint_names_the_science_the_config_and_mujoco() -> None:
    assert f"science {SCIENCE_VERSION} / config {config_hash(asdict(CONFIG))} / mujoco 4.2.0" == FP
    # which cells run does not change a cell; what computes one does
    assert config_hash(asdict(replace(CONFIG, methods=("hma",), attempts=7))) == config_hash(asdict(CONFIG))
    assert config_hash(asdict(replace(CONFIG, test_towers=3))) != config_hash(asdict(CONFIG))
    assert fingerprint(asdict(CONFIG), "4.2.1") != FP
    assert config_hash(asdict(PRESETS["full"])) != config_hash(asdict(PRESETS["ci"]))


def test_cell_specs_are_parsed_and_bad_ones_refused_in_words() -> None:
    assert parse_cell("hma:100:3") == ("hma", 100, 3)
    for bad in ("hma:100", "hma-100-3", "hma:lots:3"):
        with pytest.raises(ValueError, match=r"method:budget:attempt|integers"):
            parse_cell(bad)
    with pytest.raises(ValueError, match="not in the grid"):
        EvaluateRequest(CONFIG, only=("hma", 50, 0))
    with pytest.raises(ValueError, match="attempts 0 to 1"):
        EvaluateRequest(CONFIG, only=("hma", 10, 2))


def test_documents_are_written_whole_and_read_back(tmp_path: Path) -> None:
    folder = CellFolder(tmp_path)
    assert folder.cells() == [] and folder.grid() is None and folder.ceiling() is None
    doc = _doc("hma", 100, 1, (4, 7))
    path = folder.write_cell(doc)
    assert path == tmp_path / "cells" / "hma-100-1.json"
    assert set(json.loads(path.read_text())) == {
        *("method", "budget", "attempt", "scores", "expected_max", "placed", "terminations"),
        *("samples", "seconds", "fit_seconds", "fingerprint", "commit"),
    }
    assert folder.cells() == [doc] and folder.cell("hma", 100, 1) == doc and doc.score == 5.5
    assert [p.name for p in (tmp_path / "cells").iterdir()] == ["hma-100-1.json"]  # no temporary left
    (tmp_path / "cells" / "hma-10-0.json").write_text('{"method": "hma"}')
    with pytest.raises(CellFolderError, match=r"hma-10-0\.json: not a cell document"):
        folder.cells()


def test_a_folder_refuses_cells_of_other_science_and_widens_to_more_of_its_grid(tmp_path: Path) -> None:
    folder = CellFolder(tmp_path)
    folder.claim("ci", asdict(replace(CONFIG, methods=("mixture",), attempts=1)), FP)
    folder.claim("ci", asdict(CONFIG), FP, widen=False)  # checking one cell leaves the grid as it is
    narrow = folder.grid()
    assert narrow is not None and narrow["config"]["methods"] == ["mixture"] and narrow["config"]["attempts"] == 1
    folder.claim("ci", asdict(CONFIG), FP)
    grid = folder.grid()
    assert grid is not None and grid["config"]["methods"] == ["mixture", "hma"] and grid["config"]["attempts"] == 2
    other = fingerprint(asdict(replace(CONFIG, max_pushes=3)), "4.2.0")
    with pytest.raises(CellFolderError, match="give another folder"):
        folder.claim("ci", asdict(replace(CONFIG, max_pushes=3)), other)


def _filled(tmp_path: Path, *, skip: tuple[str, int, int] | None = None) -> CellFolder:
    folder = CellFolder(tmp_path)
    folder.claim("ci", asdict(CONFIG), FP)
    folder.write_ceiling(Ceiling((1, 2), (10, 12), (9, 9), FP))
    scores = {"hma": {10: 6, 100: 9}, "mixture": {10: 2, 100: 5}}
    for m, b, a in grid_keys(CONFIG):
        if (m, b, a) != skip:
            folder.write_cell(_doc(m, b, a, (scores[m][b] + a, scores[m][b] - a)))
    return folder


def test_a_complete_folder_assembles_its_curve_csv_png_and_readme(tmp_path: Path) -> None:
    result = assemble(_filled(tmp_path).root)
    curve = result.curve
    assert result.cells == len(grid_keys(CONFIG)) and result.missing == ()
    assert curve.expected_max == 11.0 and curve.oracle_max == 9.0
    assert curve.samples_to_90_oracle == {"hma": 100, "mixture": None}
    rows = (tmp_path / "curve.csv").read_text().splitlines()
    assert rows[0] == ",".join(CURVE_COLUMNS)
    assert rows[1].startswith("hma,10,2,6.0000,") and rows[1].endswith(f",{6 / 11:.4f}")
    assert (tmp_path / "curve.png").stat().st_size > 1000
    readme = (tmp_path / "README.md").read_text()
    assert "complete" in readme and FP in readme and "| hma | 100 |" in readme and "| mixture | not reached |" in readme


def test_assembling_refuses_missing_cells_unless_partial_and_mixed_fingerprints_always(tmp_path: Path) -> None:
    folder = _filled(tmp_path, skip=("mixture", 100, 1))
    with pytest.raises(CellFolderError, match=r"1 of 8 cells are missing \(first: mixture:100:1"):
        assemble(folder.root)
    partial = assemble(folder.root, partial=True)
    assert partial.missing == (("mixture", 100, 1),)
    assert [p.attempts for p in partial.curve.of("mixture")] == [2, 1]
    assert "partial: 7 of 8 cells" in (tmp_path / "README.md").read_text()
    assert math.isnan(partial.curve.of("mixture")[1].ci_low)
    folder.write_cell(_doc("mixture", 100, 1, (5, 5), fp="science 0 / config x / mujoco 3.3.0"))
    with pytest.raises(CellFolderError, match="another fingerprint"):
        assemble(folder.root, partial=True)
    with pytest.raises(CellFolderError, match="not a cell folder"):
        assemble(tmp_path / "nowhere")


def test_tasks_start_in_the_order_given_once_ready() -> None:
    def run(tasks: list[Task], done: dict[str, int]) -> list[str]:
        with CellPool(workers=1) as pool:
            for task, value in pool.run_ready(tasks, lambda: False):
                done[task.key] = value
        return list(done)

    def cell(done: dict[str, int]) -> Task:  # learns from the pool's result, once there is one
        return Task("cell", cell_seed, lambda: (done["pool"], "hma", 10, 0), lambda: "pool" in done)

    pool = Task("pool", cell_seed, lambda: (0, "hma", 10, 0))
    done: dict[str, int] = {}
    assert run([cell(done), pool], done) == ["pool", "cell"]  # the cell, first in order, waits for the pool
    assert done["cell"] == cell_seed(done["pool"], "hma", 10, 0)
    done = {}
    other = Task("other", cell_seed, lambda: (1, "ppo", 30, 0))
    assert run([pool, cell(done), other], done) == ["pool", "cell", "other"]  # once ready, in the order given
    stuck = [Task("never", cell_seed, lambda: (0, "hma", 10, 0), lambda: False)]
    with CellPool(workers=1) as p, pytest.raises(RuntimeError, match="can never start"):
        list(p.run_ready(stuck, lambda: False))


def test_a_folder_curve_is_imported_once_as_an_evaluation_run(tmp_path: Path) -> None:
    folder = _filled(tmp_path / "full", skip=("mixture", 100, 1))
    assemble(folder.root, partial=True)
    store = TrialStore.open(f"sqlite:///{tmp_path / 'lab.db'}")
    run_id = import_curve(store, folder.root, "v1")
    assert run_id is not None and import_curve(store, folder.root) is None  # once
    run = store.get_run(run_id)
    assert run.kind == db.RunKind.EVALUATION and run.status == db.RunStatus.FINISHED
    assert run.params["command"] == SHIPPED_COMMAND and run.params["cells"] == 7
    assert [s for s, _ in store.metrics(run_id, "score/hma")] == [10, 100]
    assert [v for _, v in store.metrics(run_id, "oracle_max")] == [9.0]
    kinds = {a.kind for a in store.model_artifacts(run_id)}
    assert kinds == {"evaluation/png", "evaluation/csv", "evaluation/readme"}
    folder.write_cell(_doc("mixture", 100, 1, (5, 5)))  # the folder gains a cell: imported again
    assert import_curve(store, folder.root) not in (None, run_id)
    assert import_curve(store, tmp_path / "empty") is None
    store.close()
