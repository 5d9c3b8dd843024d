"""``jenga evaluate``: the learning curve (Fig. 2B), run whole, resumed, cell by cell into a
folder, one cell checked alone, or a cell folder assembled."""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli._common import BarMonitor, command, json_flag, open_store, positive_int, prepare_gl, report
from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from jenga_core.experiments.assemble import AssembledCurve
    from jenga_core.experiments.cells import CellDocument
    from jenga_core.experiments.curve import Curve
    from jenga_core.experiments.evaluate import Evaluation


def add_commands(sub: Any) -> None:
    p = command(sub, "evaluate", "the learning curve (Fig. 2B): every method against sample budgets", cmd_evaluate)
    p.add_argument("--preset", choices=["ci", "full"], default=None, help="the grid and its towers (default: full)")
    p.add_argument(
        "--resume", type=int, default=None, metavar="RUN", help="go on with an interrupted, failed or cancelled run"
    )
    p.add_argument(
        "--methods", nargs="*", default=None, help="some of hma mixture feedforward ppo belief (default: the preset's)"
    )
    p.add_argument("--attempts", type=positive_int, default=None, help="attempts a cell (default: the preset's)")
    p.add_argument("--seed", type=int, default=None, help="the evaluation's seed (default: the preset's)")
    p.add_argument("--workers", type=positive_int, default=2, help="worker processes (one core each)")
    p.add_argument(
        "--ray-address",
        default=None,
        help="run the cells on this Ray cluster, e.g. auto (default: JENGA_RAY_ADDRESS; unset: worker processes)",
    )
    p.add_argument(
        "--cells",
        type=Path,
        default=None,
        metavar="DIR",
        help="a cell folder (e.g. data/evaluations/full): run only the cells it lacks, writing each as it ends",
    )
    p.add_argument(
        "--cell", default=None, metavar="METHOD:BUDGET:ATTEMPT", help="run this one cell alone (e.g. hma:100:3)"
    )
    p.add_argument("--assemble", type=Path, default=None, metavar="DIR", help="write a cell folder's curve and README")
    p.add_argument("--partial", action="store_true", help="with --assemble: draw the curve of the cells there so far")
    p.add_argument("--nice", type=int, default=0, help="lower this process's priority by N (os.nice), workers too")
    json_flag(p)


def cmd_evaluate(args: argparse.Namespace) -> int:
    prepare_gl()
    from jenga_core.experiments.cells import parse_cell
    from jenga_core.experiments.evaluate import EvaluateRequest, Evaluation
    from jenga_core.experiments.grid import PRESETS

    if args.nice:
        os.nice(args.nice)
    if args.assemble is not None:
        return _assemble(args)
    if args.resume is not None:
        if args.methods or args.attempts is not None or args.seed is not None or args.preset is not None:
            raise SystemExit(
                "jenga: --resume goes on with the run's own config: leave out --preset/--methods/--attempts/--seed"
            )
        return _resume_evaluation(args)
    args.preset = args.preset or "full"
    config = PRESETS[args.preset]
    only = None
    if args.cell is not None:
        try:
            only = parse_cell(args.cell)
        except ValueError as exc:
            raise SystemExit(f"jenga: --cell: {exc}") from exc
    changes: dict[str, Any] = {}
    if args.methods:
        changes["methods"] = tuple(args.methods)
    if args.attempts is not None:
        changes["attempts"] = args.attempts
    if args.seed is not None:
        changes["seed"] = args.seed
    try:
        config = replace(config, **changes)
        cells = None if args.cells is None else str(args.cells.resolve())
        ray = args.ray_address or get_settings().ray_address
        request = EvaluateRequest(config, args.preset, args.workers, ray, cells=cells, only=only)
    except ValueError as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    settings = get_settings()
    store = open_store()
    evaluation = Evaluation(store, settings.database, request, settings.data_dir / "evaluations")
    run_id = evaluation.open(code_version=code_version())
    what = f"cell {args.cell}" if only else f"learning curve, methods {config.methods}"
    where = f", cells in {cells}" if cells else ""
    print(f"run {run_id}: {what}, preset {args.preset}{where}", file=sys.stderr)
    return _run_evaluation(args, evaluation, run_id)


def _assemble(args: argparse.Namespace) -> int:
    from jenga_core.experiments.assemble import assemble
    from jenga_core.experiments.cells import CellFolderError

    try:
        result = assemble(args.assemble, partial=args.partial)
    except CellFolderError as exc:
        raise SystemExit(f"jenga: --assemble: {exc}") from exc
    curve = result.curve
    doc = {
        "folder": str(args.assemble),
        "preset": result.preset,
        "fingerprint": result.fingerprint,
        "cells": result.cells,
        "missing": len(result.missing),
        "expected_max": curve.expected_max,
        "oracle_max": curve.oracle_max,
        "samples_to_90_oracle": curve.samples_to_90_oracle,
        "points": [asdict(p) for p in curve.points],
        "files": {k: str(v) for k, v in result.files.items()},
    }
    return report(args, doc, lambda: _assembled_text(args.assemble, result))


def _assembled_text(folder: Path, result: AssembledCurve) -> str:
    curve = result.curve
    state = "complete" if not result.missing else f"partial, {len(result.missing)} cells missing"
    lines = [
        f"{folder}: {result.cells} cells ({state}); {result.fingerprint}",
        f"  ceilings: expected maximum {curve.expected_max:.2f}, oracle {curve.oracle_max:.2f}",
    ]
    lines += [
        f"  {p.method:12s} {p.budget:7d} samples  {p.mean:5.2f}  [{p.ci_low:5.2f}, {p.ci_high:5.2f}]  n={p.attempts}"
        for p in curve.points
    ]
    lines += [f"  {name}: {path}" for name, path in result.files.items()]
    return "\n".join(lines)


def _resume_evaluation(args: argparse.Namespace) -> int:
    from jenga_core.experiments.evaluate import Evaluation
    from jenga_core.store.store import StoreError

    settings = get_settings()
    store = open_store()
    try:
        evaluation = Evaluation.resuming(
            store,
            settings.database,
            args.resume,
            settings.data_dir / "evaluations",
            workers=args.workers,
            ray_address=args.ray_address or settings.ray_address,
        )
    except (StoreError, ValueError, TypeError) as exc:
        raise SystemExit(f"jenga: cannot resume run {args.resume}: {exc}") from exc
    print(f"run {args.resume}: learning curve resumed, methods {evaluation.request.config.methods}", file=sys.stderr)
    return _run_evaluation(args, evaluation, args.resume)


def _run_evaluation(args: argparse.Namespace, evaluation: Evaluation, run_id: int) -> int:
    settings = get_settings()
    monitor = BarMonitor("evaluating")
    try:
        curve, results = evaluation.run(monitor)
    finally:
        monitor.close()
    if evaluation.checked is not None:
        return _report_cell(args, evaluation)
    figures = evaluation.figures
    shown = {name: str(path) for name, path in figures.files.items()} if figures else {}
    left_out = figures.skipped if figures else {}
    doc = {
        "run_id": run_id,
        "expected_max": curve.expected_max,
        "oracle_max": curve.oracle_max,
        "samples_to_90": curve.samples_to_90,
        "samples_to_90_oracle": curve.samples_to_90_oracle,
        "points": [asdict(p) for p in curve.points],
        "cells": len(results),
        "csv": str(settings.data_dir / "evaluations" / f"run-{run_id}" / "curve.csv"),
        "png": str(settings.data_dir / "evaluations" / f"run-{run_id}" / "curve.png"),
        "figures": shown,
        "figures_left_out": left_out,
    }
    return report(args, doc, lambda: _curve_text(curve, doc))


def _curve_text(curve: Curve, doc: dict[str, Any]) -> str:
    from jenga_core.experiments.grid import METHODS

    lines = [f"run {doc['run_id']}: {doc['cells']} cells; expected maximum {curve.expected_max:.1f}"]
    lines += [
        f"  {method:12s} {p.budget:7d} samples  {p.mean:5.2f}  [{p.ci_low:5.2f}, {p.ci_high:5.2f}]"
        for method in METHODS
        for p in curve.of(method)
    ]
    lines.append(f"  samples to 90% of the maximum: {curve.samples_to_90}")
    lines.append(f"  {doc['csv']}\n  {doc['png']}")
    lines += [f"  {name}: {path}" for name, path in doc["figures"].items()]
    lines += [f"  {name} left out: {why}" for name, why in doc["figures_left_out"].items()]
    return "\n".join(lines)


def _report_cell(args: argparse.Namespace, evaluation: Evaluation) -> int:
    """The one cell of ``--cell``: its document, and whether it matches the folder's."""
    assert evaluation.checked is not None
    stored, fresh = evaluation.checked
    if fresh is None:
        raise SystemExit("jenga: the cell did not run")
    doc = fresh.to_json()
    if stored is not None:
        doc["matches_committed"] = stored.scores == fresh.scores
        doc["committed_scores"] = list(stored.scores)
    code = 0 if stored is None or stored.scores == fresh.scores else 1
    return report(args, doc, lambda: _cell_text(stored, fresh), code)


def _cell_text(stored: CellDocument | None, fresh: CellDocument) -> str:
    lines = [
        f"cell {fresh.name}: scores {list(fresh.scores)} (mean {fresh.score:.2f}), {fresh.seconds:.0f} s",
        f"  expected maximum {list(fresh.expected_max)}, placed {list(fresh.placed)}",
        f"  terminations {list(fresh.terminations)}; {fresh.fingerprint}",
    ]
    if stored is not None:
        same = "the same" if stored.scores == fresh.scores else "NOT the same"
        lines.append(f"  the folder's document: scores {list(stored.scores)}: {same}")
    return "\n".join(lines)
