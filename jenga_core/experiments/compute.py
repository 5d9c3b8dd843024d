"""What runs in a worker of an evaluation: an attempt's exploration pool, a test tower's two
ceilings, and a cell (its method learnt from its budget of samples, then every test tower
played), each recorded in the database as its own run.

Each function opens the database itself and takes only picklable arguments, so the same call
runs on a worker process or on a Ray cluster. :mod:`jenga_core.experiments.evaluate` hands
them to the pool by that module's path (re-exported there), which a running evaluation has
already pickled.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from jenga_core.baselines.feedforward import FeedForwardConfig, FeedForwardNet
from jenga_core.baselines.mixture import MixtureConfig, MixtureOfRegressions
from jenga_core.baselines.ppo import PPOConfig, train_ppo
from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAConfig
from jenga_core.control.mpc import MPCConfig, MPCPolicy
from jenga_core.experiments.belief_fit import fit_belief
from jenga_core.experiments.grid import (
    METHODS,
    Cell,
    CellResult,
    EvaluateConfig,
    evaluation_tower_seeds,
    pool_tower_seeds,
)
from jenga_core.experiments.players import controller_for
from jenga_core.experiments.train import BELIEF_ARTIFACT, MODEL_ARTIFACTS
from jenga_core.game.belief_choice import BeliefChoice, BeliefChoiceConfig
from jenga_core.game.choice import BlockChooser
from jenga_core.game.exploration import ExplorationConfig, explore_tower
from jenga_core.game.movability import ProbeConfig, probe_tower
from jenga_core.game.oracle import OracleController
from jenga_core.game.play import GameController, GameRecord, PlayConfig, PolicyController, play_game
from jenga_core.game.tower_belief import FILE_NAME as BELIEF_FILE
from jenga_core.game.tower_belief import LayerPatterns
from jenga_core.models.bnn import BNNConfig
from jenga_core.models.hma import HMAModel, TrainConfig, train_hma
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import ExtractionEnd
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store.recording import GameRecorder, StoreRecorder
from jenga_core.store.schema import RunKind
from jenga_core.store.store import TrialStore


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
    """Learn the cell's method and play every test tower, recorded as a game run. A belief cell
    is an HMA cell that also fits the tower belief on the pushes of its samples and chooses its
    blocks by it (:data:`~jenga_core.experiments.grid.SEED_OF`). An HMA cell's model is saved
    under ``models_dir / f"game-{game_run}"`` (when given) and listed as the game run's
    artifacts, so ``jenga play --model <game run>`` replays it and the evaluation draws its
    analysis figures from it."""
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
            chooser: Callable[[TowerSpec], BlockChooser] | None = None
            belief: LayerPatterns | None = None
            if cell.method == "belief":
                if data is None or cell.pool_run is None:
                    raise ValueError("the belief method learns from exploration data")
                fitted = belief = fit_belief(store, [cell.pool_run], pushes=len(data.push_ids()))
                choice = BeliefChoiceConfig()
                chooser = lambda spec: BeliefChoice(fitted, spec, choice)  # noqa: E731 (one game's chooser)
            if cell.method in ("hma", "belief"):
                model = fit_hma(data, cell.seed, config)
                factory = hma_controllers(model, cell.seed)
                if models_dir is not None:
                    folder = model.save(models_dir / f"game-{game_run}")
                    trained_on = {"runs": [cell.pool_run], "samples": cell.budget}
                    for kind, name in MODEL_ARTIFACTS:
                        store.add_model_artifact(game_run, kind, folder / name, trained_on)
                    if belief is not None:
                        path = belief.save(folder / BELIEF_FILE)
                        store.add_model_artifact(game_run, BELIEF_ARTIFACT, path, trained_on)
                samples = len(data) if data is not None else 0
            else:
                factory, samples = fit_method(cell.method, data, cell.budget, cell.seed, config)
            t1 = time.perf_counter()
            for tower_seed in evaluation_tower_seeds(config):
                recorder = GameRecorder(store, game_run, names)
                games.append(play_game(tower_seed, factory(tower_seed), play, recorder, chooser=chooser))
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
