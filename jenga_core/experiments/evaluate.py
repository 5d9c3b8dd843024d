"""The learning curve of the paper's Fig. 2B: for each method and sample budget, learn from that
many exploration samples and play unseen test towers (the same for every method), repeated
over attempts; scores with 95% intervals against the expected maximum.

The work is a grid of independent cells (method, budget, attempt). Each attempt first explores
one *pool* of new towers up to the largest budget (an exploration run); a cell takes the first
``budget`` samples of its attempt's pool, so budgets of one attempt are nested, as in a
learning curve. PPO learns by its own interaction with new towers, ``budget`` samples of it.
Cells run on a process pool by default, or on a Ray cluster (``ray_address``): the same
function with the same seeds either way, so the same results. Everything is recorded: the
evaluation run holds the curve (metrics ``score/<method>`` at step = budget), its CSV and PNG,
and the analysis figures (Figs. 3 to 5 of the HMA cell trained on the most samples, Fig. 6 a
push it controlled); pools and each cell's games are its child runs (parameter
``evaluation_run``), an HMA cell's game run with its model.

The grid and its seeds are :mod:`~jenga_core.experiments.grid`'s, what a worker computes
:mod:`~jenga_core.experiments.compute`'s, where it runs :mod:`~jenga_core.experiments.pool`'s and
the curve drawn from the cells :mod:`~jenga_core.experiments.curve`'s; this module runs the
evaluation as one recorded experiment.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from jenga_core.control.plot import plot_controlled_push
from jenga_core.experiments.cells import Ceiling, CellDocument, CellFolder, fingerprint

# run_cell, tower_ceiling and _collect_pool_call (with the Cell, EvaluateConfig and CellResult
# they take and give) stay importable from this module: a running evaluation has pickled them by
# this module's path for its worker processes.
from jenga_core.experiments.compute import _collect_pool_call, run_cell, tower_ceiling
from jenga_core.experiments.curve import Curve, plot_curve, summarise, write_csv
from jenga_core.experiments.figures import AnalysisFigures, analysis_figures
from jenga_core.experiments.grid import (
    MODEL_BASED,
    Cell,
    CellResult,
    EvaluateConfig,
    cell_seed,
    evaluation_tower_seeds,
    grid_keys,
    make_cell,
)
from jenga_core.experiments.monitor import Monitor, QuietMonitor, check_stop
from jenga_core.experiments.players import run_model_folder
from jenga_core.experiments.pool import CellPool, Task, always_ready
from jenga_core.models.hma import HMAModel
from jenga_core.models.transitions import TransitionSet
from jenga_core.store.schema import RunKind, RunStatus, SessionKind, StepKind
from jenga_core.store.store import RunInfo, StoreError, TrialStore


@dataclass(frozen=True)
class EvaluateRequest:
    """An evaluation to run: the config (and the preset it came from), where its cells run,
    ``cells``: a cell folder (:mod:`jenga_core.experiments.cells`) whose documents it skips and
    adds to; ``only``: run that one cell ``(method, budget, attempt)`` alone, even if the folder
    has it (to check it)."""

    config: EvaluateConfig = field(default_factory=EvaluateConfig)
    preset: str | None = None
    workers: int = 2
    ray_address: str | None = None
    cells: str | None = None
    only: tuple[str, int, int] | None = None

    def __post_init__(self) -> None:
        if self.only is not None and self.only not in grid_keys(self.config):
            method, budget, attempt = self.only
            raise ValueError(
                f"cell {method}:{budget}:{attempt} is not in the grid: methods {self.config.methods},"
                f" budgets {self.config.budgets} (ppo {self.config.ppo_budgets}),"
                f" attempts 0 to {self.config.attempts - 1}"
            )

    def params(self) -> dict[str, Any]:
        return {
            "command": "evaluate",
            "preset": self.preset,
            "workers": self.workers,
            "ray_address": self.ray_address,
            "config": asdict(self.config),
            "cells": self.cells,
            "only": None if self.only is None else list(self.only),
        }


class Evaluation:
    """The learning curve as an experiment: :meth:`open`, then :meth:`run`; writes the CSV and
    PNG under ``out_dir / f"run-{id}"``."""

    kind = RunKind.EVALUATION
    unit = "cell"

    def __init__(self, store: TrialStore, database: str, request: EvaluateRequest, out_dir: Path) -> None:
        self.store = store
        self.database = database
        self.request = request
        self.out_dir = out_dir
        self.run_id: int | None = None
        self.figures: AnalysisFigures | None = None
        """Figs. 3 to 5 of the best-trained HMA cell, once :meth:`run` has drawn them."""
        self.code_version = "unknown"
        """The code version recorded with the run and its cell documents (``commit``)."""
        self.checked: tuple[CellDocument | None, CellDocument | None] | None = None
        """For a request of ``only`` one cell: the folder's document of it (None: none) and the one
        just computed, once :meth:`run` has run it."""

    @classmethod
    def resuming(
        cls,
        store: TrialStore,
        database: str,
        run_id: int,
        out_dir: Path,
        *,
        workers: int = 2,
        ray_address: str | None = None,
    ) -> Evaluation:
        """Evaluation run ``run_id`` (interrupted, failed or cancelled), set running again to go on
        where it stopped: its config comes from its own parameters; :meth:`run` then keeps the
        exploration pools and cells that finished and runs only the rest (the same seeds, so the
        same curve as an uninterrupted run)."""
        info = store.get_run(run_id)
        if info.kind != RunKind.EVALUATION:
            raise StoreError(f"run {run_id} is a {info.kind.value} run, not an evaluation")
        stored = info.params.get("config")
        if not isinstance(stored, dict):
            raise StoreError(f"evaluation run {run_id} has no config parameter to go on from")
        config = EvaluateConfig.from_json(stored)
        preset, cells, only = (info.params.get(k) for k in ("preset", "cells", "only"))
        request = EvaluateRequest(
            config,
            preset if isinstance(preset, str) else None,
            workers,
            ray_address,
            cells if isinstance(cells, str) else None,
            (str(only[0]), int(only[1]), int(only[2])) if isinstance(only, list) else None,
        )
        store.reopen_run(run_id)
        evaluation = cls(store, database, request, out_dir)
        evaluation.run_id = run_id
        return evaluation

    def open(self, code_version: str = "unknown", session: SessionKind = SessionKind.SIM) -> int:
        req = self.request
        self.code_version = code_version
        self.run_id = self.store.open_run(
            RunKind.EVALUATION, req.params(), seed=req.config.seed, code_version=code_version, session=session
        )
        return self.run_id

    @property
    def fingerprint(self) -> str:
        """What this evaluation's cells are computed by (:func:`~jenga_core.experiments.cells.fingerprint`)."""
        return fingerprint(asdict(self.request.config), mujoco.__version__)

    def run(self, monitor: Monitor | None = None) -> tuple[Curve, list[CellResult]]:
        """Compute the cells not yet done (of this run, after a resume; of the cell folder, when
        given), each attempt's pool first (or one an earlier evaluation of the same fingerprint
        left in the database), and the curve of every cell known; returns it and this run's
        cells. With a cell folder each cell's document is written as soon as it finishes, and
        the curve is of every document in the folder."""
        if self.run_id is None:
            raise RuntimeError("open the evaluation before running it")
        mon = monitor or QuietMonitor()
        req, run_id, config = self.request, self.run_id, self.request.config
        fp = self.fingerprint
        folder = CellFolder(Path(req.cells)) if req.cells is not None else None
        stored: dict[tuple[str, int, int], CellDocument] = {}
        if folder is not None:
            folder.claim(req.preset, asdict(config), fp, widen=req.only is None)
            stored = {d.key: d for d in folder.cells()}
        keys = [req.only] if req.only is not None else [k for k in grid_keys(config) if k not in stored]
        pools = self._finished_pools()
        results = self._finished_cells(pools)
        done = {(r.cell.method, r.cell.budget, r.cell.attempt) for r in results}
        keys = [k for k in keys if k not in done]
        need = self._pools_needed(keys, pools)
        tests = evaluation_tower_seeds(config)
        has_ceiling = folder is not None and self._stored_ceiling(folder, tests) is not None
        probes = len(tests) if config.expected_max and not has_ceiling else 0
        mon.opened(run_id, probes + len(set(need) - set(pools)) + len(keys) + 1, self.unit)
        stop = mon.stop_requested
        with self.store.closing(run_id), CellPool(req.workers, req.ray_address) as pool:
            check_stop(mon)
            ceiling = self._ceiling(pool, folder, tests, stop, mon)
            tasks = self._tasks(keys, need, pools, (self.out_dir / f"run-{run_id}" / "models").resolve())
            new: list[CellDocument] = []
            for task, value in pool.run_ready(tasks, stop):
                mon.advanced(1)
                if task.key[0] == "pool":
                    pools[value[0]] = value[1]
                    mon.phase(f"explored the pool of attempt {task.key[1]}")
                    continue
                mon.phase("cell {}:{}:{} done".format(*task.key))
                result: CellResult = value
                results.append(result)
                doc = self.document(result, ceiling)
                new.append(doc)
                cell = result.cell
                self.store.log_metric(run_id, f"cell/{cell.method}", result.score, cell.budget, StepKind.ITERATION)
                if folder is not None and doc.key not in stored:
                    folder.write_cell(doc)
            if req.only is not None:
                self.checked = (stored.get(req.only), new[0] if new else None)
            known = {d.key: d for d in [*stored.values(), *(self.document(r, ceiling) for r in results)]}
            curve = summarise(list(known.values()), config, ceiling)
            self._finish(curve, results, folder)
            mon.advanced(1)
        return curve, results

    def _pools_needed(self, keys: Sequence[tuple[str, int, int]], pools: dict[int, int]) -> dict[int, int]:
        """Attempt -> samples its pool needs (its largest model-based budget to run); ``pools`` gains
        the pools an earlier evaluation of the same fingerprint left that are large enough."""
        need: dict[int, int] = {}
        for m, b, a in keys:
            if m in MODEL_BASED:
                need[a] = max(need.get(a, 0), b)
        for a, samples in need.items():
            if a not in pools and (reused := self._reusable_pool(a, samples)) is not None:
                pools[a] = reused
        return need

    def _tasks(
        self, keys: Sequence[tuple[str, int, int]], need: Mapping[int, int], pools: dict[int, int], models: Path
    ) -> list[Task]:
        """Attempt by attempt, the pool to explore (if missing), then the cells; a model-based
        cell is ready once its attempt's pool is in ``pools`` (filled as pools finish)."""
        run_id, config, db = self.run_id, self.request.config, self.database
        tasks: list[Task] = []
        for attempt in sorted({a for _, _, a in keys}):
            if attempt in need and attempt not in pools:
                pool_args = (db, run_id, attempt, config)
                extra = {"samples": need[attempt], "fingerprint": self.fingerprint}
                tasks.append(Task(("pool", attempt), _collect_pool_call, functools.partial(tuple, (pool_args, extra))))
            for m, b, a in (k for k in keys if k[2] == attempt):

                def cell_args(m: str = m, b: int = b, a: int = a) -> tuple[Any, ...]:
                    return db, run_id, make_cell(config, m, b, a, pools.get(a)), config, models

                ready = functools.partial(operator.contains, pools, a) if m in MODEL_BASED else always_ready
                tasks.append(Task((m, b, a), run_cell, cell_args, ready))
        return tasks

    def document(self, result: CellResult, ceiling: Ceiling | None) -> CellDocument:
        """``result`` as a cell document, with the ceiling's expected maximum of each test tower."""
        cell = result.cell
        return CellDocument(
            method=cell.method,
            budget=cell.budget,
            attempt=cell.attempt,
            scores=result.scores,
            expected_max=ceiling.expected_max if ceiling is not None else (),
            placed=result.placed,
            terminations=result.terminations,
            samples=result.samples,
            seconds=result.fit_seconds + result.play_seconds,
            fit_seconds=result.fit_seconds,
            fingerprint=self.fingerprint,
            commit=self.code_version,
        )

    def _stored_ceiling(self, folder: CellFolder, tests: Sequence[int]) -> Ceiling | None:
        ceiling = folder.ceiling()
        if ceiling is None or ceiling.fingerprint != self.fingerprint or list(ceiling.tower_seeds) != list(tests):
            return None
        return ceiling

    def _ceiling(
        self, pool: CellPool, folder: CellFolder | None, tests: Sequence[int], stop: Callable[[], bool], mon: Monitor
    ) -> Ceiling | None:
        """The test towers' ceilings: the folder's, or measured (and written to the folder)."""
        config = self.request.config
        if not config.expected_max:
            return None
        if folder is not None and (stored := self._stored_ceiling(folder, tests)) is not None:
            return stored
        found: dict[int, tuple[int, int]] = {}
        for seed, expected, oracle in pool.run(tower_ceiling, [(t, config) for t in tests], stop):
            found[seed] = (expected, oracle)
            mon.advanced(1)
            mon.phase(f"ceiling of test tower {len(found)} of {len(tests)} measured")
        ceiling = Ceiling(
            tuple(tests), tuple(found[t][0] for t in tests), tuple(found[t][1] for t in tests), self.fingerprint
        )
        if folder is not None:
            folder.write_ceiling(ceiling)
        if math.isfinite(ceiling.oracle_mean):
            self.store.log_metric(self.run_id or 0, "oracle_max", ceiling.oracle_mean, 0, StepKind.ITERATION)
        return ceiling

    def _finish(self, curve: Curve, results: Sequence[CellResult], folder: CellFolder | None) -> None:
        """The curve's metrics and files (CSV, PNG; in a cell folder, its README too), and the
        analysis figures of this run's cells, recorded as the run's artifacts."""
        run_id, config = self.run_id, self.request.config
        assert run_id is not None
        for p in curve.points:
            self.store.log_metric(run_id, f"score/{p.method}", p.mean, p.budget, StepKind.ITERATION)
        if math.isfinite(curve.expected_max):
            self.store.log_metric(run_id, "expected_max", curve.expected_max, 0, StepKind.ITERATION)
        out = self.out_dir / f"run-{run_id}"
        files = [
            ("evaluation/csv", write_csv(out / "curve.csv", curve)),
            ("evaluation/png", plot_curve(out / "curve.png", curve)),
        ]
        fig6 = self._controlled_push(results, out / "fig6_controlled_push.png")
        if fig6 is not None:
            files.append(("evaluation/fig6", fig6))
        self.figures = self._analysis(results, config, out)
        if self.figures is not None:
            files.extend((f"evaluation/{name}", path) for name, path in self.figures.files.items())
        for kind, path in files:
            self.store.add_model_artifact(run_id, kind, path, {"cells": len(results)})

    def _reusable_pool(self, attempt: int, samples: int) -> int | None:
        """A finished pool of ``attempt`` of at least ``samples`` samples that an evaluation of the
        same fingerprint and seed recorded (its first samples are this attempt's), or None."""
        params = {"command": "evaluate/pool", "attempt": attempt, "fingerprint": self.fingerprint}
        params["seed"] = self.request.config.seed
        runs = self.store.list_runs(kind=RunKind.EXPLORATION, status=RunStatus.FINISHED, params=params, limit=1000)
        fits = [r for r in runs if int(r.params.get("samples", 0)) >= samples]
        return max(fits, key=lambda r: (int(r.params["samples"]), r.id)).id if fits else None

    def _children(self, kind: RunKind, command: str) -> list[RunInfo]:
        """This evaluation's finished child runs of ``command``, oldest first."""
        params = {"command": command, "evaluation_run": self.run_id}
        return self.store.list_runs(
            kind=kind, status=RunStatus.FINISHED, params=params, newest_first=False, limit=1_000_000
        )

    def _finished_pools(self) -> dict[int, int]:
        """Attempt -> pool run of the exploration pools that finished (none for a new run)."""
        return {int(r.params["attempt"]): r.id for r in self._children(RunKind.EXPLORATION, "evaluate/pool")}

    def _finished_cells(self, pools: Mapping[int, int]) -> list[CellResult]:
        """The cells that finished (none for a new run), with their recorded scores; their times
        are not kept (NaN). A cell is kept only if it learnt from the pool its attempt has now."""
        config, kept = self.request.config, []
        for r in self._children(RunKind.GAME, "evaluate/cell"):
            method, budget, attempt = str(r.params["method"]), int(r.params["budget"]), int(r.params["attempt"])
            pool_run = r.params.get("pool_run")
            if method not in config.methods or budget not in config.budgets_of(method):
                continue
            if pool_run != pools.get(attempt) and method in MODEL_BASED:
                continue
            scores = tuple(self.store.game_scores(r.id))
            if len(scores) != config.test_towers:
                continue
            cell = Cell(method, budget, attempt, cell_seed(config.seed, method, budget, attempt), pool_run)
            kept.append(CellResult(cell, r.id, scores, math.nan, math.nan))
        return kept

    def _analysis(self, results: Sequence[CellResult], config: EvaluateConfig, folder: Path) -> AnalysisFigures | None:
        """Figs. 3 to 5 of the HMA cell trained on the most samples (first attempt), from its
        saved model and the samples it learnt from; Fig. 5 on the first test tower."""
        hma = [r for r in results if r.cell.method == "hma" and r.cell.pool_run is not None]
        if not hma:
            return None
        pick = max(hma, key=lambda r: (r.cell.budget, -r.cell.attempt))
        assert pick.cell.pool_run is not None
        model = HMAModel.load(run_model_folder(self.store, pick.game_run))
        data = TransitionSet.from_store(self.store, [pick.cell.pool_run]).take_first(pick.cell.budget)
        return analysis_figures(model, data, folder, evaluation_tower_seeds(config)[0])

    def _controlled_push(self, results: Sequence[CellResult], path: Path) -> Path | None:
        """Fig. 6 from the games: the longest push of the best-trained HMA cell (else of any
        cell), with the contact points and headings its controller chose."""
        if not results:
            return None
        pick = max(results, key=lambda r: (r.cell.method == "hma", r.cell.budget, -r.cell.attempt))
        arrays = self.store.run_samples(pick.game_run)
        if not len(arrays):
            return None
        ids, counts = np.unique(arrays.push_id, return_counts=True)
        rows = arrays.push_id == ids[int(np.argmax(counts))]
        title = f"{pick.cell.method}, {pick.cell.budget} samples: a controlled push (game run {pick.game_run})"
        return plot_controlled_push(arrays.state[rows], arrays.action[rows], path, title)
