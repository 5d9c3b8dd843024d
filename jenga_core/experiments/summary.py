"""Summary statistics of game series: the mean with its 95% interval (Student t), and a series'
scores against its ceilings, its endings and the paper's Table 1.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np
from scipy import stats

from jenga_core.game.play import GameRecord, table1_counts
from jenga_core.game.termination import Termination

MIN_CI_VALUES = 2
"""Fewest values a 95% interval of the mean is drawn from (Student t needs one degree of freedom)."""


def mean_ci95(values: list[float]) -> tuple[float, float, float]:
    """Mean and the 95% interval of the mean (Student t); the interval is NaN under 2 values."""
    n = len(values)
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(np.mean(values))
    if n < MIN_CI_VALUES:
        return mean, float("nan"), float("nan")
    half = float(stats.t.ppf(0.975, n - 1)) * float(np.std(values, ddof=1)) / np.sqrt(n)
    return mean, mean - half, mean + half


_DAMAGED = (Termination.BLOCK_DROPPED, Termination.TOWER_TOPPLED)
"""Game endings that damaged the tower (the others: every block tried, the push budget spent)."""


def games_summary(results: list[tuple[GameRecord, int | None]]) -> dict[str, Any]:
    """Scores of a game series: each game's score and ceiling, their mean with its 95%
    interval, the fraction of the ceiling reached, terminations and the paper's Table 1."""
    games = [g for g, _ in results]
    scores = [float(g.score) for g in games]
    mean, lo, hi = mean_ci95(scores)
    expected = [e for _, e in results if e is not None]
    oracle = [g.oracle_max for g in games if g.oracle_max is not None]
    with_oracle = [float(g.score) for g in games if g.oracle_max is not None]
    return {
        "tower_seeds": [g.tower_seed for g in games],
        "scores": scores,
        "expected_max": [e for _, e in results],
        "score_mean": mean,
        "score_ci95": [lo, hi],
        "expected_max_mean": sum(expected) / len(expected) if expected else None,
        "fraction_of_max": (sum(scores) / sum(expected)) if expected and sum(expected) else None,
        "oracle_max": [g.oracle_max for g in games],
        "oracle_max_mean": sum(oracle) / len(oracle) if oracle else None,
        "fraction_of_oracle": (sum(with_oracle) / sum(oracle)) if oracle and sum(oracle) else None,
        "clean_endings": sum(g.termination not in _DAMAGED for g in games),
        "terminations": [g.termination.value for g in games],
        "table1": asdict(table1_counts(games)),
        "wall_time": sum(g.wall_time for g in games),
    }
