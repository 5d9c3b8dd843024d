"""``jenga bench evaluate``: learning-curve cells per hour on 1 and 2 workers, and the hours the
full grid needs at those costs."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from jenga_core.experiments.compute import collect_pool, run_cell
from jenga_core.experiments.grid import PRESETS, CellResult, EvaluateConfig, cells_of
from jenga_core.experiments.pool import CellPool
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore


@dataclass(frozen=True)
class WorkerRate:
    workers: int
    cells: int
    wall_s: float
    cells_per_hour: float


@dataclass(frozen=True)
class EvaluateBench:
    """``full_curve_hours``: the ``full`` preset's cells at the measured costs on 2 workers:
    each cell's fit (PPO's scaled with its budget, which its time is proportional to; the
    model-based fits taken at the bench budget, so a lower bound for them) plus its games."""

    budget: int
    test_towers: int
    rates: list[WorkerRate]
    fit_seconds: dict[str, float]
    play_seconds: dict[str, float]
    """Per method, mean seconds to learn from ``budget`` samples, and to play one test tower."""
    full_cells: int
    full_curve_hours: float


def bench_evaluate(
    folder: Path, budget: int = 100, methods: tuple[str, ...] = ("hma", "mixture", "feedforward", "ppo")
) -> EvaluateBench:
    """The same cells (one per method, ``budget`` samples, one test tower, whole games) on 1
    worker, then on 2; the database and pool under ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{folder / 'bench.db'}"
    config = EvaluateConfig(
        methods=methods, budgets=(budget,), ppo_budgets=(budget,), attempts=1, test_towers=1, expected_max=False
    )
    store = TrialStore.open(url)
    evaluation = store.open_run(db.RunKind.EVALUATION, {"command": "bench evaluate"})
    store.close()
    _, pool_run = collect_pool(url, evaluation, 0, config)
    cells = cells_of(config, {0: pool_run})
    rates = []
    fit: dict[str, list[float]] = {m: [] for m in methods}
    play: dict[str, list[float]] = {m: [] for m in methods}
    for workers in (1, 2):
        t0 = time.perf_counter()
        calls = [(url, evaluation, c, config) for c in cells]
        with CellPool(workers) as pool:
            results: list[CellResult] = list(pool.run(run_cell, calls, lambda: False))
        wall = time.perf_counter() - t0
        rates.append(WorkerRate(workers, len(results), wall, 3600.0 * len(results) / wall))
        for r in results:
            fit[r.cell.method].append(r.fit_seconds)
            play[r.cell.method].append(r.play_seconds)
    fit_s = {m: float(np.mean(v)) for m, v in fit.items()}
    play_s = {m: float(np.mean(v)) for m, v in play.items()}
    full = replace(PRESETS["full"], methods=methods)
    grid = cells_of(full, dict.fromkeys(range(full.attempts), 0))
    total = 0.0
    for cell in grid:
        # PPO's fit is its own interaction with the rig: proportional to its budget
        scale = cell.budget / budget if cell.method == "ppo" else 1.0
        total += fit_s[cell.method] * scale + play_s[cell.method] * full.test_towers
    return EvaluateBench(budget, 1, rates, fit_s, play_s, len(grid), total / 2 / 3600)
