"""The learning curve: seeds from coordinates only, points with intervals, samples to 90% of
the maximum, a recorded evaluation with child runs, CSV and PNG, and the same scores whether a
cell runs in this process or on the worker pool."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest
from sqlalchemy import update

from jenga_core.experiments.cells import Ceiling, CellDocument
from jenga_core.experiments.compute import collect_pool, run_cell
from jenga_core.experiments.curve import CURVE_COLUMNS, summarise
from jenga_core.experiments.evaluate import EvaluateRequest, Evaluation
from jenga_core.experiments.figures import FIGURE_FILES
from jenga_core.experiments.grid import PRESETS, EvaluateConfig, cell_seed, cells_of
from jenga_core.experiments.monitor import QuietMonitor
from jenga_core.experiments.players import run_model_folder
from jenga_core.experiments.pool import CellPool
from jenga_core.game.tower_belief import LayerPatterns
from jenga_core.models.hma import HMAModel
from jenga_core.store import schema as db
from jenga_core.store.cancelled import RunCancelled
from jenga_core.store.store import StoreError, TrialStore

TINY = EvaluateConfig(methods=("hma",), budgets=(12,), attempts=1, test_towers=1, max_pushes=1, bnn_iterations=200)


def test_cells_cover_the_grid_with_seeds_of_their_coordinates_only() -> None:
    config = replace(PRESETS["ci"], methods=("hma", "ppo"))
    cells = cells_of(config, {0: 11, 1: 12})
    assert len(cells) == config.attempts * (len(config.budgets) + len(config.ppo_budgets))
    assert {c.pool_run for c in cells if c.method == "hma"} == {11, 12}
    assert {c.pool_run for c in cells if c.method == "ppo"} == {None}
    assert len({c.seed for c in cells}) == len(cells)
    assert cell_seed(0, "hma", 10, 1) == cell_seed(0, "hma", 10, 1) != cell_seed(1, "hma", 10, 1)


def test_bad_configs_are_refused() -> None:
    with pytest.raises(ValueError, match="methods"):
        EvaluateConfig(methods=("chess",))
    with pytest.raises(ValueError, match="increasing"):
        EvaluateConfig(budgets=(100, 10))
    with pytest.raises(ValueError, match="attempts"):
        EvaluateConfig(attempts=0)


def _result(method: str, budget: int, attempt: int, scores: tuple[int, ...]) -> CellDocument:
    n = len(scores)
    return CellDocument(
        method, budget, attempt, scores, (10,) * n, scores, ("all_explored",) * n, budget, 1.0, 0.5, "fp", "c"
    )


def test_the_summary_has_intervals_and_the_samples_to_90_percent() -> None:
    config = EvaluateConfig(methods=("hma", "mixture"), budgets=(10, 100, 1000), attempts=2, test_towers=2)
    results = [
        _result("hma", 10, 0, (4, 6)), _result("hma", 10, 1, (6, 8)),
        _result("hma", 100, 0, (9, 10)), _result("hma", 100, 1, (10, 9)),
        _result("mixture", 10, 0, (1, 1)), _result("mixture", 10, 1, (3, 3)),
        _result("mixture", 1000, 0, (9, 9)), _result("mixture", 1000, 1, (9, 10)),
    ]  # fmt: skip
    curve = summarise(results, config, Ceiling((1, 2), (10, 10), (9, 11), "fp"))
    hma = curve.of("hma")
    assert [p.budget for p in hma] == [10, 100] and hma[0].mean == pytest.approx(6.0)
    assert hma[0].ci_low < 6.0 < hma[0].ci_high
    assert curve.expected_max == 10.0 and curve.oracle_max == 10.0
    assert curve.samples_to_90 == {"hma": 100, "mixture": 1000}
    assert summarise(results, config, Ceiling((1, 2), (12, 12), (6, 7), "fp")).samples_to_90_oracle == {
        "hma": 10,
        "mixture": 1000,
    }


def test_an_evaluation_records_its_curve_children_csv_and_png(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'jenga.db'}"
    store = TrialStore.open(url)
    evaluation = Evaluation(store, url, EvaluateRequest(TINY, workers=1), tmp_path / "evaluations")
    run_id = evaluation.open()
    curve, results = evaluation.run()
    assert store.get_run(run_id).status == db.RunStatus.FINISHED
    assert [p.budget for p in curve.of("hma")] == [12]
    children = store.list_runs(params={"evaluation_run": run_id}, limit=100)
    assert sorted(r.kind.value for r in children) == ["exploration", "game"]
    assert {r.id for r in children if r.kind == db.RunKind.GAME} == {r.game_run for r in results}
    assert [v for _, v in store.metrics(run_id, "score/hma")] == [p.mean for p in curve.of("hma")]
    # Figs. 3 to 6 among its files; a figure the 12 samples cannot give is left out with its reason
    figures = evaluation.figures
    assert figures is not None and {"fig3", "fig5"} <= set(figures.files)
    assert set(figures.files) | set(figures.skipped) == set(FIGURE_FILES)
    assert all(figures.skipped.values())
    kinds = {a.kind for a in store.model_artifacts(run_id)}
    assert kinds == {"evaluation/csv", "evaluation/png", "evaluation/fig6"} | {f"evaluation/{n}" for n in figures.files}
    # the HMA cell's model is saved with its game run and loads back
    (game,) = results
    assert HMAModel.load(run_model_folder(store, game.game_run)).concepts.clusters
    rows = list(csv.DictReader((tmp_path / "evaluations" / f"run-{run_id}" / "curve.csv").open()))
    assert tuple(rows[0]) == CURVE_COLUMNS
    assert [(r["method"], r["budget"], r["attempts"]) for r in rows] == [("hma", "12", "1")]
    assert float(rows[0]["fraction_of_max"]) == pytest.approx(curve.of("hma")[0].mean / curve.expected_max)
    assert (tmp_path / "evaluations" / f"run-{run_id}" / "curve.png").stat().st_size > 1000

    # the same cell on the worker pool gives the same scores as in this process
    cell = results[0].cell
    with CellPool(workers=1) as pool:
        (pooled,) = pool.run(run_cell, [(url, run_id, cell, TINY, None)], lambda: False)
    assert pooled.scores == results[0].scores
    store.close()


def test_the_ray_path_runs_the_same_functions_with_the_same_results() -> None:
    ray = pytest.importorskip("ray")
    calls = [(0, "hma", b, a) for b in (10, 100) for a in range(3)]
    with CellPool(workers=1) as pool:
        local = sorted(pool.run(cell_seed, calls, lambda: False))
    # a one-node cluster on loopback, no dashboard; CellPool joins it (ray.init is idempotent)
    ray.init(address="local", num_cpus=1, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    try:
        with CellPool(ray_address="auto") as pool:
            on_ray = sorted(pool.run(cell_seed, calls, lambda: False))
    finally:
        ray.shutdown()
    assert on_ray == local == sorted(cell_seed(*c) for c in calls)


class _StopAfterFirstCell(QuietMonitor):
    """Asks the evaluation to stop once its first cell has finished (as a crash or a cancel would)."""

    def __init__(self, probes: int) -> None:
        self.advances, self.before_cells = 0, probes + 1  # the probes, then the one pool

    def advanced(self, n: int = 1) -> None:
        self.advances += n

    def stop_requested(self) -> bool:
        return self.advances > self.before_cells


def test_a_stopped_evaluation_resumes_keeping_what_finished_and_gives_the_same_curve(tmp_path: Path) -> None:
    config = EvaluateConfig(
        methods=("mixture",), budgets=(12, 20, 30), attempts=1, test_towers=1, max_pushes=1, expected_max=False
    )
    url = f"sqlite:///{tmp_path / 'jenga.db'}"
    store = TrialStore.open(url)
    first = Evaluation(store, url, EvaluateRequest(config, workers=1), tmp_path / "evaluations")
    run_id = first.open()
    with pytest.raises(RunCancelled):
        first.run(_StopAfterFirstCell(probes=0))
    assert store.get_run(run_id).status == db.RunStatus.CANCELLED

    def finished_cells() -> dict[int, int]:
        runs = store.list_runs(kind=db.RunKind.GAME, params={"evaluation_run": run_id}, limit=100)
        return {r.id: int(r.params["budget"]) for r in runs if r.status == db.RunStatus.FINISHED}

    stopped = finished_cells()
    assert stopped, "no cell finished before the stop"
    # a cell killed mid-way leaves its game run interrupted (cells still running at a cancel finish)
    killed = max(stopped)
    with store.engine.begin() as conn:
        conn.execute(update(db.Run).where(db.Run.id == killed).values(status=db.RunStatus.INTERRUPTED))
    before = finished_cells()
    assert killed not in before
    pools = store.list_runs(kind=db.RunKind.EXPLORATION, params={"evaluation_run": run_id}, limit=100)
    again = Evaluation.resuming(store, url, run_id, tmp_path / "evaluations", workers=1)
    assert store.get_run(run_id).status == db.RunStatus.RUNNING and again.request.config == config
    curve, results = again.run()
    assert store.get_run(run_id).status == db.RunStatus.FINISHED
    after = finished_cells()
    kept = {r.game_run for r in results}
    assert set(before) <= kept and killed not in kept and len(results) == 3  # the killed cell alone is redone
    assert set(after) == kept and sorted(after.values()) == [12, 20, 30]
    assert store.list_runs(kind=db.RunKind.EXPLORATION, params={"evaluation_run": run_id}, limit=100) == pools
    # the same seeds: an uninterrupted evaluation draws the same curve
    whole = Evaluation(store, url, EvaluateRequest(config, workers=1), tmp_path / "evaluations")
    whole.open()
    same, _ = whole.run()
    assert [(p.budget, p.mean) for p in same.points] == [(p.budget, p.mean) for p in curve.points]
    with pytest.raises(StoreError, match="only an interrupted, failed or cancelled run goes on"):
        Evaluation.resuming(store, url, run_id, tmp_path / "evaluations")
    store.close()


def test_a_belief_cell_is_the_hma_cell_choosing_its_blocks_by_the_belief_of_its_pushes(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'jenga.db'}"
    store = TrialStore.open(url)
    config = replace(TINY, methods=("hma", "belief"), max_pushes=2, expected_max=False)
    _, pool = collect_pool(url, 0, 0, config)
    cells = {c.method: c for c in cells_of(config, {0: pool})}
    assert cells["belief"].seed == cells["hma"].seed, "the same HMA model and controllers"
    results = {m: run_cell(url, 0, c, config, tmp_path / "models") for m, c in cells.items()}
    folder = run_model_folder(store, results["belief"].game_run)
    belief = LayerPatterns.load(folder / "tower_belief.json")
    assert 0 < belief.pushes_seen <= 12, "fitted on the pushes of the cell's 12 samples only"
    assert not (run_model_folder(store, results["hma"].game_run) / "tower_belief.json").exists()
    games = store.tower_outcomes(results["belief"].game_run)
    assert games and all(len(g.pushes) <= 2 for g in games)
    store.close()
