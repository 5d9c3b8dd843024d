"""The grid of a learning curve: what it measures (:class:`EvaluateConfig` and its presets), its
cells (method, sample budget, attempt) with their seeds, and what a finished cell holds.

A cell's seed and its attempt's pool towers come from the curve's seed and the cell's
coordinates only, so a cell computes the same wherever and whenever it runs: on any worker, on a
Ray cluster, or after a resume.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from jenga_core.baselines.ppo import MIN_PPO_SAMPLES
from jenga_core.experiments.play import PLAY_SEED
from jenga_core.game.exploration import tower_seeds
from jenga_core.models.hma import MIN_TRAINING_SAMPLES

METHODS = ("hma", "mixture", "feedforward", "ppo", "belief")
"""Every method the curve knows, in the order it is drawn. ``belief`` is HMA choosing its blocks
by the tower belief (:mod:`jenga_core.game.belief_choice`) fitted on the same samples; the
others play in the paper's random order."""
MODEL_BASED = ("hma", "mixture", "feedforward", "belief")
SEED_OF = {"belief": "hma"}
"""Methods that learn with another's cell seed: a belief cell's HMA model and controllers are
the hma cell's of the same budget and attempt, so that the two differ only in the block choice."""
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


def cell_seed(base: int, method: str, budget: int, attempt: int) -> int:
    """The cell's seed, from the curve's seed and the cell's coordinates only."""
    index = METHODS.index(SEED_OF.get(method, method))
    return int(np.random.SeedSequence([base, index, budget, attempt]).generate_state(1)[0])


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


def evaluation_tower_seeds(config: EvaluateConfig) -> list[int]:
    """The test towers every cell plays."""
    return tower_seeds(config.test_seed, config.test_towers)
