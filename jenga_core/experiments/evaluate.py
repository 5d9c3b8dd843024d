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
"""

from __future__ import annotations

import csv
import functools
import math
import operator
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jenga_core.baselines.feedforward import FeedForwardConfig, FeedForwardNet
from jenga_core.baselines.mixture import MixtureConfig, MixtureOfRegressions
from jenga_core.baselines.ppo import MIN_PPO_SAMPLES, PPOConfig, train_ppo
from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAConfig
from jenga_core.control.mpc import MPCConfig, MPCPolicy
from jenga_core.control.plot import plot_controlled_push
from jenga_core.experiments.cells import Ceiling, CellDocument, CellFolder, fingerprint
from jenga_core.experiments.figures import AnalysisFigures, analysis_figures
from jenga_core.experiments.monitor import Monitor, QuietMonitor, check_stop
from jenga_core.experiments.play import PLAY_SEED, controller_for, mean_ci95, run_model_folder
from jenga_core.experiments.train import MODEL_ARTIFACTS
from jenga_core.files import atomic_path
from jenga_core.game.exploration import ExplorationConfig, explore_tower, tower_seeds
from jenga_core.game.movability import ProbeConfig, probe_tower
from jenga_core.game.oracle import OracleController
from jenga_core.game.play import GameController, GameRecord, PlayConfig, PolicyController, play_game
from jenga_core.models.bnn import BNNConfig
from jenga_core.models.hma import MIN_TRAINING_SAMPLES, HMAModel, TrainConfig, train_hma
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ExtractionEnd
from jenga_core.store.cancelled import RunCancelled
from jenga_core.store.recording import GameRecorder, StoreRecorder
from jenga_core.store.schema import RunKind, RunStatus, SessionKind, StepKind
from jenga_core.store.store import RunInfo, StoreError, TrialStore

METHODS = ("hma", "mixture", "feedforward", "ppo")
"""Every method the curve knows, in the order it is drawn."""
MODEL_BASED = ("hma", "mixture", "feedforward")
MIN_BUDGET = max(MIN_TRAINING_SAMPLES, MIN_PPO_SAMPLES)
"""Fewest samples a budget of the curve may be: what HMA and PPO each need to train on, a count."""
MAX_ATTEMPTS = 100
"""Most attempts of each point of the curve (a guard), a count."""
MAX_TEST_TOWERS = 100
"""Most unseen test towers every cell plays (a guard), a count."""


@dataclass(frozen=True)
class EvaluateConfig:
    """What a learning curve measures.

    ``budgets``: exploration samples for the model-based methods (log scale);
    ``ppo_budgets``: PPO's own samples; ``attempts`` repetitions of each point; ``test_towers``
    unseen towers from ``test_seed`` played by every cell; ``max_pushes`` per test game (None:
    the whole game); ``bnn_iterations`` ADVI iterations of HMA (None: the BNN's default).
    """

    methods: tuple[str, ...] = METHODS
    budgets: tuple[int, ...] = (10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000)
    ppo_budgets: tuple[int, ...] = (100, 1000, 10_000, 30_000, 100_000)
    attempts: int = 10
    test_towers: int = 5
    test_seed: int = PLAY_SEED
    seed: int = 0
    max_pushes: int | None = None
    bnn_iterations: int | None = None
    expected_max: bool = True
    """Probe each test tower for its movable playable blocks (the curve's ceiling line)."""
    max_pool_towers: int = 1000
    """Towers one pool may explore at most (a guard: ~45 pushes, ~500 samples a tower)."""

    def __post_init__(self) -> None:
        unknown = set(self.methods) - set(METHODS)
        if unknown or not self.methods:
            raise ValueError(f"methods must be some of {METHODS}, got {self.methods}")
        for name, budgets in (("budgets", self.budgets), ("ppo_budgets", self.ppo_budgets)):
            if not budgets or min(budgets) < MIN_BUDGET or list(budgets) != sorted(set(budgets)):
                raise ValueError(f"{name} must be increasing sample counts of at least {MIN_BUDGET}, got {budgets}")
        if not 1 <= self.attempts <= MAX_ATTEMPTS:
            raise ValueError(f"attempts must be 1 to {MAX_ATTEMPTS}, got {self.attempts}")
        if not 1 <= self.test_towers <= MAX_TEST_TOWERS:
            raise ValueError(f"test_towers must be 1 to {MAX_TEST_TOWERS}, got {self.test_towers}")

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> EvaluateConfig:
        """The config of its ``asdict`` form (lists for tuples, as JSON has them)."""
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**fields)

    def budgets_of(self, method: str) -> tuple[int, ...]:
        return self.ppo_budgets if method == "ppo" else self.budgets

    @property
    def pool_samples(self) -> int:
        """Samples each attempt's exploration pool holds (the largest model-based budget)."""
        return max(self.budgets) if any(m in MODEL_BASED for m in self.methods) else 0


PRESETS: dict[str, EvaluateConfig] = {
    "full": EvaluateConfig(),
    "ci": EvaluateConfig(
        budgets=(10, 30, 100),
        ppo_budgets=(30, 100),
        attempts=2,
        test_towers=1,
        max_pushes=3,
        bnn_iterations=1000,
    ),
}
"""``full``: the paper's curve (hours here); ``ci``: a few minutes, for checks."""


@dataclass(frozen=True)
class Cell:
    """One point of one attempt: learn ``method`` from ``budget`` samples (of pool run
    ``pool_run``; PPO: its own), then play the test towers."""

    method: str
    budget: int
    attempt: int
    seed: int
    pool_run: int | None


@dataclass(frozen=True)
class CellResult:
    """A finished cell: its game run, and per test tower the score, the blocks placed and how
    the game ended; ``samples`` learnt from (PPO: its own interaction)."""

    cell: Cell
    game_run: int
    scores: tuple[int, ...]
    fit_seconds: float
    play_seconds: float
    placed: tuple[int, ...] = ()
    terminations: tuple[str, ...] = ()
    samples: int = 0

    @property
    def score(self) -> float:
        """Mean consecutive extractions over the test towers."""
        return float(np.mean(self.scores))


@dataclass(frozen=True)
class CurvePoint:
    method: str
    budget: int
    attempts: int
    mean: float
    ci_low: float
    ci_high: float


@dataclass(frozen=True)
class Curve:
    """The learning curve: its points and two ceilings, the expected maximum (mean movable
    playable blocks of the test towers) and the oracle's mean score on them (NaN when not
    measured); per method, the samples needed to reach 90% of each (None: never)."""

    points: tuple[CurvePoint, ...]
    expected_max: float
    test_tower_seeds: tuple[int, ...]
    samples_to_90: dict[str, int | None] = field(default_factory=dict)
    oracle_max: float = math.nan
    samples_to_90_oracle: dict[str, int | None] = field(default_factory=dict)

    def of(self, method: str) -> list[CurvePoint]:
        return sorted((p for p in self.points if p.method == method), key=lambda p: p.budget)


def cell_seed(base: int, method: str, budget: int, attempt: int) -> int:
    """The cell's seed, from the curve's seed and the cell's coordinates only."""
    return int(np.random.SeedSequence([base, METHODS.index(method), budget, attempt]).generate_state(1)[0])


def pool_tower_seeds(base: int, attempt: int, n: int) -> list[int]:
    return [int(s) for s in np.random.SeedSequence([base, 7919, attempt]).generate_state(n)]


def grid_keys(config: EvaluateConfig) -> list[tuple[str, int, int]]:
    """Every cell's ``(method, budget, attempt)``, attempt-major (so early attempts finish whole
    curves first)."""
    return [(m, b, a) for a in range(config.attempts) for m in config.methods for b in config.budgets_of(m)]


def cells_of(config: EvaluateConfig, pools: Mapping[int, int]) -> list[Cell]:
    """Every cell, attempt-major, the model-based ones learning from their attempt's pool."""
    return [make_cell(config, m, b, a, pools.get(a)) for m, b, a in grid_keys(config)]


def make_cell(config: EvaluateConfig, method: str, budget: int, attempt: int, pool_run: int | None) -> Cell:
    seed = cell_seed(config.seed, method, budget, attempt)
    return Cell(method, budget, attempt, seed, None if method == "ppo" else pool_run)


# -- what runs in a worker ---------------------------------------------------------------
def collect_pool(
    database: str,
    evaluation_run: int,
    attempt: int,
    config: EvaluateConfig,
    *,
    samples: int | None = None,
    fingerprint: str | None = None,
) -> tuple[int, int]:
    """Explore new towers until ``samples`` samples (default ``config.pool_samples``) are
    recorded; returns the attempt and the pool's run id. Towers are explored whole, in the
    attempt's order, so a smaller pool is the start of a larger one: a cell's first ``budget``
    samples are the same in both. ``fingerprint`` is recorded with the pool, so later
    evaluations computed by the same science find and reuse it."""
    store = TrialStore.open(database, recover=False)
    try:
        explore = ExplorationConfig()
        wanted = config.pool_samples if samples is None else samples
        params: dict[str, Any] = {"command": "evaluate/pool", "evaluation_run": evaluation_run, "attempt": attempt}
        params["samples"] = wanted
        params["seed"] = config.seed
        if fingerprint is not None:
            params["fingerprint"] = fingerprint
        run_id = store.open_run(RunKind.EXPLORATION, params, seed=config.seed)
        with store.closing(run_id):
            total = 0
            for tower_seed in pool_tower_seeds(config.seed, attempt, config.max_pool_towers):
                tower = explore_tower(tower_seed, explore, StoreRecorder(store, run_id))
                total += tower.n_samples
                if total >= wanted:
                    break
            else:
                raise RuntimeError(f"{config.max_pool_towers} towers gave only {total} samples")
        return attempt, run_id
    finally:
        store.close()


def _collect_pool_call(args: tuple[Any, ...], keywords: dict[str, Any]) -> tuple[int, int]:
    """:func:`collect_pool` with keyword arguments, as one picklable call for a worker."""
    return collect_pool(*args, **keywords)


def expected_maximum(tower_seed: int) -> int:
    """Movable playable blocks of the tower: the most consecutive extractions it allows."""
    stats = probe_tower(tower_seed, ProbeConfig(drift_time=0.0))
    return round(stats.movable_fraction * len(stats.blocks))


def tower_ceiling(tower_seed: int, config: EvaluateConfig) -> tuple[int, int, int]:
    """The two ceilings of a test tower: ``(tower_seed, expected maximum, oracle score)``, the
    oracle (:mod:`jenga_core.game.oracle`) playing the cells' game with perfect knowledge. A
    game of ``max_pushes`` pushes extracts at most that many blocks, so the expected maximum
    is capped at it."""
    expected = expected_maximum(tower_seed)
    if config.max_pushes is not None:
        expected = min(expected, config.max_pushes)
    oracle = play_game(tower_seed, OracleController(), PlayConfig(max_pushes=config.max_pushes))
    return tower_seed, expected, oracle.score


ControllerFactory = Callable[[int], GameController]
"""A controller for one game, given the tower's seed (controllers hold per-game state)."""


def fit_hma(data: TransitionSet | None, seed: int, config: EvaluateConfig) -> HMAModel:
    """HMA's concepts and BNN learnt from ``data`` (ADVI for ``config.bnn_iterations``)."""
    if data is None:
        raise ValueError("HMA learns from exploration data")
    dyn = BNNConfig(seed=seed)
    if config.bnn_iterations is not None:
        dyn = replace(dyn, iterations=config.bnn_iterations)
    model, _ = train_hma(data, TrainConfig(dynamics=dyn, seed=seed))
    return model


def hma_controllers(model: HMAModel, seed: int) -> ControllerFactory:
    """HMA's belief-aware controllers over ``model``, one a game, seeded by the tower and ``seed``."""
    hma = HMAConfig()
    return lambda tower_seed: controller_for(model, tower_seed ^ seed, noise=False, config=hma)


def fit_method(
    method: str, data: TransitionSet | None, budget: int, seed: int, config: EvaluateConfig
) -> tuple[ControllerFactory, int]:
    """Learn ``method`` from ``data`` (PPO: from ``budget`` samples of its own) and return a
    factory of its game controllers and the samples it learnt from. Baselines play through the
    MPC (one fixed rollout, no concepts); HMA through its belief-aware controller."""
    if method == "ppo":
        policy = train_ppo(PPOConfig(seed=seed), samples=budget, seed=seed)
        return (lambda _tower_seed: policy), policy.trained_samples
    if data is None:
        raise ValueError(f"{method} learns from exploration data")
    if method == "hma":
        return hma_controllers(fit_hma(data, seed, config), seed), len(data)
    if method in ("mixture", "feedforward"):
        dynamics: MixtureOfRegressions | FeedForwardNet = (
            MixtureOfRegressions(MixtureConfig(seed=seed))
            if method == "mixture"
            else FeedForwardNet(FeedForwardConfig(seed=seed))
        )
        dynamics.fit(data)
        mpc = MPCConfig()
        return (lambda tower_seed: PolicyController(MPCPolicy(dynamics, replace(mpc, seed=tower_seed ^ seed)))), len(
            data
        )
    raise ValueError(f"unknown method {method!r}; known: {METHODS}")


def run_cell(
    database: str, evaluation_run: int, cell: Cell, config: EvaluateConfig, models_dir: Path | None = None
) -> CellResult:
    """Learn the cell's method and play every test tower, recorded as a game run. An HMA cell's
    model is saved under ``models_dir / f"game-{game_run}"`` (when given) and listed as the
    game run's artifacts, so ``jenga play --model <game run>`` replays it and the evaluation
    draws its analysis figures from it."""
    store = TrialStore.open(database, recover=False)
    try:
        params = {
            "command": "evaluate/cell",
            "evaluation_run": evaluation_run,
            "method": cell.method,
            "budget": cell.budget,
            "attempt": cell.attempt,
            "pool_run": cell.pool_run,
        }
        game_run = store.open_run(RunKind.GAME, params, seed=cell.seed)
        names = tuple(c.label for c in Concept)
        play = PlayConfig(max_pushes=config.max_pushes)
        games: list[GameRecord] = []
        with store.closing(game_run):
            t0 = time.perf_counter()
            data = None
            if cell.pool_run is not None:
                data = TransitionSet.from_store(store, [cell.pool_run]).take_first(cell.budget)
            if cell.method == "hma":
                model = fit_hma(data, cell.seed, config)
                factory = hma_controllers(model, cell.seed)
                if models_dir is not None:
                    folder = model.save(models_dir / f"game-{game_run}")
                    trained_on = {"runs": [cell.pool_run], "samples": cell.budget}
                    for kind, name in MODEL_ARTIFACTS:
                        store.add_model_artifact(game_run, kind, folder / name, trained_on)
                samples = len(data) if data is not None else 0
            else:
                factory, samples = fit_method(cell.method, data, cell.budget, cell.seed, config)
            t1 = time.perf_counter()
            for tower_seed in evaluation_tower_seeds(config):
                games.append(play_game(tower_seed, factory(tower_seed), play, GameRecorder(store, game_run, names)))
        return CellResult(
            cell,
            game_run,
            tuple(g.score for g in games),
            t1 - t0,
            time.perf_counter() - t1,
            placed=tuple(sum(e.end == ExtractionEnd.PLACED for e in g.extractions) for g in games),
            terminations=tuple(g.termination.value for g in games),
            samples=samples,
        )
    finally:
        store.close()


def evaluation_tower_seeds(config: EvaluateConfig) -> list[int]:
    """The test towers every cell plays."""
    return tower_seeds(config.test_seed, config.test_towers)


# -- where cells run ----------------------------------------------------------------------
def _always() -> bool:
    return True


@dataclass(frozen=True)
class Task:
    """One call for :meth:`CellPool.run_ready`: ``fn(*args())`` once ``ready()`` (its arguments
    are made when it starts: a cell's pool run exists by then); ``key`` names it."""

    key: Any
    fn: Callable[..., Any]
    args: Callable[[], tuple[Any, ...]]
    ready: Callable[[], bool] = _always


class CellPool:
    """Runs functions of this module on worker processes (``concurrent.futures``) or on a Ray
    cluster (``ray_address``, e.g. "auto" or "ray://host:10001"): one code path, at most
    ``workers`` calls at a time, results as each finishes."""

    def __init__(self, workers: int = 2, ray_address: str | None = None) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers
        self.ray_address = ray_address
        self._pool: ProcessPoolExecutor | None = None
        self._ray: Any = None

    def __enter__(self) -> CellPool:
        if self.ray_address is not None:
            import ray  # noqa: PLC0415 - optional: only when a cluster is configured

            ray.init(address=self.ray_address, ignore_reinit_error=True, log_to_driver=False)
            self._ray = ray
        else:
            # spawn: the parent may run server threads, which fork would copy half-way
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], stop: Callable[[], bool]) -> Iterator[Any]:
        """``fn(*args)`` for each of ``calls``, yielded as they finish; once ``stop()`` the
        calls not yet started are dropped and :class:`RunCancelled` is raised."""
        tasks = [Task(i, fn, functools.partial(tuple, args)) for i, args in enumerate(calls)]
        for _, result in self.run_ready(tasks, stop):
            yield result

    def run_ready(self, tasks: Sequence[Task], stop: Callable[[], bool]) -> Iterator[tuple[Task, Any]]:
        """Each task's call, started in the order given as soon as it is ready and a worker is
        free; yields ``(task, result)`` as each finishes (the caller's bookkeeping between two
        yields can make later tasks ready). Once ``stop()`` the tasks not yet started are
        dropped and :class:`RunCancelled` is raised; RuntimeError if tasks are left that
        nothing running can make ready."""
        waiting = list(tasks)
        running: dict[Any, Task] = {}
        try:
            while waiting or running:
                for task in list(waiting):
                    if len(running) >= self.workers:
                        break
                    if task.ready():
                        waiting.remove(task)
                        running[self._submit(task.fn, task.args())] = task
                if not running:
                    raise RuntimeError(f"{len(waiting)} tasks can never start (first: {waiting[0].key!r})")
                for handle in self._finished(list(running)):
                    yield running.pop(handle), self._result(handle)
                if stop():
                    raise RunCancelled("cancelled on request")
        finally:
            for handle in running:
                self._cancel(handle)

    def _submit(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        if self._ray is not None:
            return self._ray.remote(fn).remote(*args)
        assert self._pool is not None, "use CellPool as a context manager"
        return self._pool.submit(fn, *args)

    def _finished(self, handles: list[Any]) -> list[Any]:
        """The handles that finished within a second (an empty list if none did)."""
        if self._ray is not None:
            done, _ = self._ray.wait(handles, num_returns=1, timeout=1.0)
            return list(done)
        done, _ = wait(handles, timeout=1.0, return_when=FIRST_COMPLETED)
        return list(done)

    def _result(self, handle: Any) -> Any:
        return self._ray.get(handle) if self._ray is not None else handle.result()

    def _cancel(self, handle: Any) -> None:
        if self._ray is not None:
            self._ray.cancel(handle)
        else:
            handle.cancel()


# -- the evaluation run -------------------------------------------------------------------
def summarise(docs: Sequence[CellDocument], config: EvaluateConfig, ceiling: Ceiling | None = None) -> Curve:
    """Points with their 95% intervals over attempts, and the samples to reach 90% of each
    ceiling (the first budget whose mean does)."""
    points = []
    exp_max = ceiling.expected_max_mean if ceiling is not None else math.nan
    oracle = ceiling.oracle_mean if ceiling is not None else math.nan
    reach: dict[str, int | None] = {}
    reach_oracle: dict[str, int | None] = {}
    for method in config.methods:
        reach[method] = reach_oracle[method] = None
        for budget in config.budgets_of(method):
            scores = [d.score for d in docs if d.method == method and d.budget == budget]
            if not scores:
                continue
            mean, lo, hi = mean_ci95(scores)
            points.append(CurvePoint(method, budget, len(scores), mean, lo, hi))
            if reach[method] is None and mean >= 0.9 * exp_max:
                reach[method] = budget
            if reach_oracle[method] is None and mean >= 0.9 * oracle:
                reach_oracle[method] = budget
    tests = ceiling.tower_seeds if ceiling is not None else tuple(evaluation_tower_seeds(config))
    return Curve(tuple(points), exp_max, tests, reach, oracle, reach_oracle)


CURVE_COLUMNS = ("method", "budget", "attempts", "mean", "ci_low", "ci_high", "fraction_of_max")


def write_csv(path: Path, curve: Curve) -> Path:
    """One row per point: :data:`CURVE_COLUMNS` (``fraction_of_max``: the mean over the expected
    maximum; empty without it)."""
    with atomic_path(path) as tmp, tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CURVE_COLUMNS)
        for method in METHODS:
            for p in curve.of(method):
                frac = f"{p.mean / curve.expected_max:.4f}" if curve.expected_max > 0 else ""
                w.writerow([method, p.budget, p.attempts, f"{p.mean:.4f}", _num(p.ci_low), _num(p.ci_high), frac])
    return path


def _num(x: float) -> str:
    return f"{x:.4f}" if math.isfinite(x) else ""


def plot_curve(path: Path, curve: Curve, title: str | None = None) -> Path:
    """Fig. 2B: consecutive extractions against samples (log), 95% bands, the two ceilings."""
    fig = Figure(figsize=(6.4, 4.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = {"hma": "#1b9e77", "mixture": "#d95f02", "feedforward": "#7570b3", "ppo": "#e7298a"}
    labels = {"hma": "HMA", "mixture": "mixture of regressions", "feedforward": "feed-forward NN", "ppo": "PPO"}
    for method in METHODS:
        pts = curve.of(method)
        if not pts:
            continue
        x = [p.budget for p in pts]
        ax.plot(x, [p.mean for p in pts], "o-", color=colours[method], label=labels[method])
        lo = [max(0.0, p.ci_low) if math.isfinite(p.ci_low) else p.mean for p in pts]  # scores are >= 0
        hi = [p.ci_high if math.isfinite(p.ci_high) else p.mean for p in pts]
        ax.fill_between(x, lo, hi, color=colours[method], alpha=0.15)
    if math.isfinite(curve.expected_max):
        ax.axhline(curve.expected_max, color="black", ls="--", lw=1, label="expected maximum (static)")
    if math.isfinite(curve.oracle_max):
        ax.axhline(curve.oracle_max, color="grey", ls=":", lw=1.2, label="oracle (perfect knowledge)")
    ax.set_xscale("log")
    ax.set_xlabel("samples (exploration; PPO: its own interaction)")
    ax.set_ylabel("consecutive extractions")
    ax.set_ylim(bottom=0)
    ax.legend(frameon=False, fontsize=8, loc="center left")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    return path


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

                ready = functools.partial(operator.contains, pools, a) if m in MODEL_BASED else _always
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
