"""``jenga train``: exploration data -> concepts -> BNN, a recorded training run."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli._common import BarMonitor, command, json_flag, open_store, positive_int, report
from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from jenga_core.models.hma import TrainReport


def add_commands(sub: Any) -> None:
    p = command(sub, "train", "exploration data -> concepts -> BNN; recorded as a training run", cmd_train)
    p.add_argument("--runs", type=int, nargs="*", default=None, help="exploration run ids (default: all finished)")
    p.add_argument("--samples", type=positive_int, default=None, help="train on the first N samples only")
    p.add_argument("--seed", type=int, default=0, help="seed of the concept fits and the BNN")
    p.add_argument("--iterations", type=positive_int, default=None, help="ADVI iterations (default: BNNConfig's)")
    p.add_argument("--out", type=Path, default=None, help="also write the model folder here")
    json_flag(p)


def cmd_train(args: argparse.Namespace) -> int:
    from jenga_core.experiments.train import Training, TrainRequest
    from jenga_core.store.store import StoreError

    store = open_store()
    try:
        runs = tuple(args.runs) if args.runs else None
        request = TrainRequest(runs=runs, samples=args.samples, seed=args.seed, iterations=args.iterations)
        training = Training(store, request, get_settings().models_dir)
        run_id = training.open(code_version=code_version())
    except (ValueError, StoreError) as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    samples = len(training.data or ())
    print(f"run {run_id}: training HMA on {samples} samples of run(s) {training.runs}", file=sys.stderr)
    monitor = BarMonitor("training")
    try:
        model, trained, folder = training.run(monitor)
    finally:
        monitor.close()
    if args.out is not None:
        model.save(args.out)
    doc = {"run_id": run_id, "model": str(folder), **asdict(trained)}
    if args.out is not None:
        doc["copy"] = str(args.out)
    return report(args, doc, lambda: _train_text(run_id, trained, folder))


def _train_text(run_id: int, trained: TrainReport, folder: Path) -> str:
    return "\n".join(
        [
            f"run {run_id}: trained on {trained.samples} samples ({trained.pushes} pushes) -> {folder}",
            f"  concepts found {', '.join(trained.concepts_found)}; samples per concept {trained.concept_counts}",
            f"  all four in {trained.consistency.complete} of {trained.consistency.repeats} mixture fits",
            f"  {trained.concept_seconds:.1f} s concepts, {trained.dynamics_seconds:.1f} s BNN (ADVI)",
        ]
    )
