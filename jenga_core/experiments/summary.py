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


BELIEF_AFTER = (0, 5, 10, 20)
"""After how many pushes of a game its tower belief is scored (:func:`belief_calibration`)."""
CALIBRATION_BINS = 5
"""Equal-width bins of P(loose) in a calibration table."""
EVEN_ODDS = 0.5
"""P(loose) from which a block is predicted loose (the accuracy's cut)."""


def belief_calibration(
    games: list[GameRecord], after: tuple[int, ...] = BELIEF_AFTER, bins: int = CALIBRATION_BINS
) -> list[dict[str, Any]]:
    """How well the games' tower beliefs predict the truth (:attr:`GameRecord.movable`, the
    tower as built): after ``k`` pushes of each game, P(loose) of the blocks not pushed yet
    against whether they were movable; once over all of them, once (``felt``) over those whose
    layer has had a block pushed (where a push could teach the belief something). Each: the
    blocks scored, the Brier score, that of the constant loose fraction (``brier_constant``), the
    accuracy of P(loose) >= 0.5, the mean P(loose), the loose fraction and a calibration table
    over ``bins`` equal bins. Games without a belief or a truth are left out; so is a ``k`` no
    game reached."""
    out: list[dict[str, Any]] = []
    for k in after:
        every: list[tuple[float, float]] = []
        felt: list[tuple[float, float]] = []
        for g in games:
            if g.movable is None or len(g.tower_beliefs) <= k:
                continue
            pushed = {3 * p.layer + p.position for p in g.pushes[:k]}
            layers = {p.layer for p in g.pushes[:k]}
            belief = g.tower_beliefs[k]
            for i, y in enumerate(g.movable):
                if i in pushed or np.isnan(y) or np.isnan(belief[i]):
                    continue
                every.append((float(belief[i]), float(y)))
                if i // 3 in layers:
                    felt.append((float(belief[i]), float(y)))
        scores = _prediction_scores(every, bins)
        if scores is not None:
            out.append({"after": k, **scores, "felt": _prediction_scores(felt, bins)})
    return out


def _prediction_scores(pairs: list[tuple[float, float]], bins: int) -> dict[str, Any] | None:
    """Scores of ``(P(loose), truth)`` pairs (None without any): see :func:`belief_calibration`."""
    if not pairs:
        return None
    p, y = np.array(pairs).T
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.digitize(p, edges) - 1, 0, bins - 1)
    table = [
        {
            "p_low": float(edges[b]),
            "p_high": float(edges[b + 1]),
            "blocks": int((which == b).sum()),
            "mean_p": float(p[which == b].mean()) if (which == b).any() else None,
            "loose_fraction": float(y[which == b].mean()) if (which == b).any() else None,
        }
        for b in range(bins)
    ]
    return {
        "blocks": len(p),
        "brier": float(np.mean((p - y) ** 2)),
        "brier_constant": float(np.mean((y.mean() - y) ** 2)),
        "accuracy": float(np.mean((p >= EVEN_ODDS) == (y == 1.0))),
        "mean_p": float(p.mean()),
        "loose_fraction": float(y.mean()),
        "calibration": table,
    }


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
    table1 = table1_counts(games)
    tried = table1.all.push_tries
    placed = sum(g.placed for g in games)
    samples = sum(g.n_samples for g in games)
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
        "table1": asdict(table1),
        "push_success": table1.all.rate("push") if tried else None,
        "pushes_per_extraction": tried / placed if placed else None,
        "samples_per_extraction": samples / placed if placed else None,
        "skipped": [len(g.skipped) for g in games],
        "belief": belief_calibration(games),
        "wall_time": sum(g.wall_time for g in games),
    }
