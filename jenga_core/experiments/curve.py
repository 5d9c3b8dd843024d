"""The learning curve of Fig. 2B from its cells: the points (mean and 95% interval over
attempts of each method and budget), the two ceilings and the samples each method needs to
reach 90% of them; written as a CSV and drawn as the figure.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jenga_core.experiments.cells import Ceiling, CellDocument
from jenga_core.experiments.grid import METHODS, EvaluateConfig, evaluation_tower_seeds
from jenga_core.experiments.summary import mean_ci95
from jenga_core.files import atomic_path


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
    colours = {"hma": "#1b9e77", "mixture": "#d95f02", "feedforward": "#7570b3", "ppo": "#e7298a", "belief": "#66a61e"}
    labels = {
        "hma": "HMA",
        "mixture": "mixture of regressions",
        "feedforward": "feed-forward NN",
        "ppo": "PPO",
        "belief": "HMA, belief choice",
    }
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
    ax.legend(frameon=False, fontsize=8, loc="lower right", ncol=2)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    return path
