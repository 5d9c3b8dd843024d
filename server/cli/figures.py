"""``jenga concepts``, ``jenga figures`` and ``jenga table1``: the paper's figures and Table 1
from recorded runs and trained models."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli._common import (
    command,
    json_flag,
    open_store,
    positive_int,
    prepare_gl,
    report,
    resolve_model,
    transitions,
)
from server.settings import get_settings

if TYPE_CHECKING:
    from jenga_core.concepts.consistency import ConsistencyReport
    from jenga_core.experiments.figures import AnalysisFigures
    from jenga_core.game.play import Table1

RUNS_HELP = "exploration run ids (default: all finished)"


def add_commands(sub: Any) -> None:
    p = command(sub, "concepts", "learn concepts from exploration: consistency and Fig. 3", cmd_concepts)
    p.add_argument("--runs", type=int, nargs="*", default=None, help=RUNS_HELP)
    p.add_argument("--samples", type=positive_int, default=None, help="use only the first N samples")
    p.add_argument("--seed", type=int, default=0, help="seed of the fits (their draws of 80 samples)")
    p.add_argument("--repeats", type=positive_int, default=10, help="mixture fits, each on a fresh draw")
    p.add_argument("--plot", type=Path, default=None, help="PNG path (default: data/figures/concepts.png)")
    json_flag(p)

    p = command(sub, "figures", "the paper's Fig. 3, 4 and 5 for a trained model, as PNGs", cmd_figures)
    p.add_argument("--model", default="shipped", help="training run id, a model folder, or 'shipped'")
    p.add_argument("--runs", type=int, nargs="*", default=None, help=RUNS_HELP)
    p.add_argument("--seed", type=int, default=1000, help="tower whose stuck and easy pushes Fig. 5 shows")
    p.add_argument("--out", type=Path, default=None, help="folder (default: data/figures/<model>)")
    json_flag(p)

    p = command(sub, "table1", "the paper's Table 1 (push, extract, place tries and successes) of runs", cmd_table1)
    p.add_argument("--runs", type=int, nargs="+", required=True, help="exploration or game run ids")
    json_flag(p)


def cmd_concepts(args: argparse.Namespace) -> int:
    import numpy as np

    from jenga_core.concepts.consistency import learn_concepts
    from jenga_core.concepts.features import feature_index
    from jenga_core.concepts.plot import plot_concepts

    store = open_store()
    data, runs = transitions(store, args.runs, args.samples)
    chosen, found = learn_concepts(data.features(), data.push, seed=args.seed, repeats=args.repeats)
    out = args.plot or get_settings().data_dir / "figures" / "concepts.png"
    plot_concepts(chosen, data.features(), out)
    doc = {"runs": runs, "samples": len(data), "figure": str(out), **asdict(found)}
    doc["chosen"] = [
        {
            "concept": c.concept.label,
            "weight": c.weight,
            "motion": float(c.mean[feature_index("dq_x")]),
            "force": float(np.hypot(c.mean[feature_index("f_x")], c.mean[feature_index("f_y")])),
        }
        for c in chosen.clusters
    ]
    return report(args, doc, lambda: _concepts_text(found, len(data), runs, out))


def _concepts_text(found: ConsistencyReport, samples: int, runs: list[int], out: Path) -> str:
    lines = [
        f"concepts from {samples} samples of run(s) {runs}; {found.repeats} fits of 80 samples each",
        f"  all four concepts found in {found.complete} of {found.repeats}; clusters kept {found.clusters_kept}",
        "  concept      found  motion mm/sample      force N            depth mm",
    ]
    lines += [
        f"  {c.concept:<12} {c.found:>3}   {c.motion_mean * 1e3:6.3f} +/- {c.motion_sd * 1e3:5.3f}"
        f"   {c.force_mean:6.3f} +/- {c.force_sd:5.3f}   {c.depth_mean * 1e3:6.1f} +/- {c.depth_sd * 1e3:4.1f}"
        for c in found.concepts
    ]
    lines.append(f"  figure: {out}")
    return "\n".join(lines)


def cmd_figures(args: argparse.Namespace) -> int:
    """The paper's Fig. 3 (concepts), Fig. 4 (friction cone; resistance against height) and
    Fig. 5 (belief over a stuck and an easy push) for a trained model, as PNGs."""
    prepare_gl()
    from jenga_core.experiments.figures import analysis_figures
    from jenga_core.models.hma import HMAModel

    store = open_store()
    folder = resolve_model(store, args.model)
    model = HMAModel.load(folder)
    data, runs = transitions(store, args.runs, None)
    out = args.out or get_settings().data_dir / "figures" / folder.name
    figures = analysis_figures(model, data, out, args.seed)
    cone, resistance = figures.friction_cone, figures.resistance_height
    doc = {
        "model": str(folder),
        "exploration_runs": runs,
        "folder": str(out),
        "files": {name: str(path) for name, path in figures.files.items()},
        "skipped": figures.skipped,
        "friction_cone": asdict(cone) if cone is not None else None,
        "resistance_height": asdict(resistance) if resistance is not None else None,
        "final_beliefs": figures.final_beliefs,
    }
    return report(args, doc, lambda: _figures_text(figures, folder, out))


def _figures_text(figures: AnalysisFigures, folder: Path, out: Path) -> str:
    cone, resistance = figures.friction_cone, figures.resistance_height
    lines = [f"figures of {folder} in {out}"]
    if cone is not None:
        lines.append(
            f"  Fig. 4A: {cone.inside:.1%} of predicted forces inside the friction cone (mu {cone.mu}, "
            f"tolerance {cone.tolerance} N); measured {cone.measured_inside:.1%}"
        )
    if resistance is not None:
        lines.append(
            f"  Fig. 4B: resistance against height: predicted slope {resistance.slope:.2f} N/m "
            f"(rank correlation {resistance.rank_correlation:+.2f}); measured {resistance.measured_slope:.2f} N/m "
            f"({resistance.measured_rank_correlation:+.2f})"
        )
    lines += [
        f"  Fig. 5: {name}: final belief " + ", ".join(f"{label} {v:.2f}" for label, v in p.items())
        for name, p in figures.final_beliefs.items()
    ]
    lines += [f"  {name} left out: {why}" for name, why in figures.skipped.items()]
    return "\n".join(lines)


def cmd_table1(args: argparse.Namespace) -> int:
    from jenga_core.game.play import table1_counts

    store = open_store()
    towers = store.tower_outcomes(args.runs)
    table = table1_counts(towers)
    doc = {"runs": args.runs, "towers": len(towers), **asdict(table)}
    return report(args, doc, lambda: f"Table 1 over {len(towers)} tower(s) of run(s) {args.runs}\n{table1_text(table)}")


def table1_text(table: Table1) -> str:
    """Table 1 as printed: tries and successes of each action, all blocks, side and middle ones."""
    lines = ["  blocks  action   tries  successes"]
    for label, counts in (("all", table.all), ("side", table.side), ("middle", table.middle)):
        for action in ("push", "extract", "place"):
            tries = getattr(counts, f"{action}_tries")
            ok = getattr(counts, f"{action}_successes")
            rate = f"{100 * ok / tries:.1f}%" if tries else "-"
            lines.append(f"  {label:<7} {action:<8} {tries:>5}  {ok:>5} ({rate})")
    return "\n".join(lines)
