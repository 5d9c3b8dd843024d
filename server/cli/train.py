"""``jenga train`` (exploration data -> concepts -> BNN, a recorded training run) and
``jenga train-segnet`` (the segmentation network on synthetic frames of the emulated rig)."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli._common import BarMonitor, command, json_flag, open_store, positive_int, prepare_gl, report
from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from jenga_core.models.hma import TrainReport

SEGNET_VALIDATION_SEED = 1000
"""``jenga train-segnet`` scores held-out frames rendered from its seed plus this."""
SEGNET_DEFAULTS: dict[str, float] = {
    "frames": 600,
    "epochs": 25,
    "plain_share": 0.1,
    "min_pushed": 0,
    "max_pushed": 3,
    "push_range": 0.04,
    "shadow_share": 1.0,
}
"""``jenga train-segnet``'s defaults: ``TrainConfig``'s and ``SyntheticConfig``'s, written here so
that building the parser imports neither torch nor MuJoCo (a test holds them equal)."""


def add_commands(sub: Any) -> None:
    p = command(sub, "train", "exploration data -> concepts -> BNN; recorded as a training run", cmd_train)
    p.add_argument("--runs", type=int, nargs="*", default=None, help="exploration run ids (default: all finished)")
    p.add_argument("--samples", type=positive_int, default=None, help="train on the first N samples only")
    p.add_argument("--seed", type=int, default=0, help="seed of the concept fits and the BNN")
    p.add_argument("--iterations", type=positive_int, default=None, help="ADVI iterations (default: BNNConfig's)")
    p.add_argument("--out", type=Path, default=None, help="also write the model folder here")
    json_flag(p)
    _add_train_segnet(sub)


def cmd_train(args: argparse.Namespace) -> int:
    from jenga_core.experiments.train import Training, TrainRequest
    from jenga_core.game.tower_belief import FILE_NAME as BELIEF_FILE
    from jenga_core.store.errors import StoreError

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
        shutil.copyfile(folder / BELIEF_FILE, Path(args.out) / BELIEF_FILE)  # the belief fitted beside it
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


def _add_train_segnet(sub: Any) -> None:
    p = command(
        sub,
        "train-segnet",
        "train the segmentation network on synthetic rig frames; score it on held-out frames; write its weights",
        cmd_train_segnet,
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the frames and the training")
    p.add_argument("--frames", type=int, default=SEGNET_DEFAULTS["frames"], help="synthetic frames to train on")
    p.add_argument("--epochs", type=int, default=SEGNET_DEFAULTS["epochs"], help="passes over the frames")
    p.add_argument("--validation", type=int, default=40, help="held-out frames scored at the end")
    share = SEGNET_DEFAULTS["plain_share"]
    p.add_argument("--plain-share", type=float, default=share, help="share of plain-look frames")
    p.add_argument("--plain-disturbed", action="store_true", help="plain-look frames show a disturbed tower")
    p.add_argument(
        "--min-pushed", type=int, default=SEGNET_DEFAULTS["min_pushed"], help="slid blocks a frame, at least"
    )
    p.add_argument("--max-pushed", type=int, default=SEGNET_DEFAULTS["max_pushed"], help="slid blocks a frame, at most")
    p.add_argument(
        "--push-range", type=float, default=SEGNET_DEFAULTS["push_range"], help="how far blocks slide out, m"
    )
    p.add_argument("--shadow-share", type=float, default=SEGNET_DEFAULTS["shadow_share"], help="share with shadows")
    p.add_argument("--out", type=Path, required=True, help="the weights file (.npz)")
    json_flag(p, "print the training facts written into the file's metadata as one JSON object on stdout")


def cmd_train_segnet(args: argparse.Namespace) -> int:
    """Render, train, score on held-out frames (seed + 1000) and write the weights with the
    training facts in their metadata (:mod:`jenga_core.perception.train_segnet`)."""
    prepare_gl()
    import torch

    from jenga_core.perception.segnet import save_segnet
    from jenga_core.perception.synthetic import SyntheticConfig
    from jenga_core.perception.train_segnet import TrainConfig, render_patches, train_segnet

    synthetic = replace(
        SyntheticConfig(),
        min_pushed=args.min_pushed,
        max_pushed=args.max_pushed,
        push_range=args.push_range,
        shadow_share=args.shadow_share,
    )
    config = TrainConfig(
        seed=args.seed,
        frames=args.frames,
        epochs=args.epochs,
        plain_share=args.plain_share,
        plain_disturbed=args.plain_disturbed,
        synthetic=synthetic,
    )
    t0 = time.perf_counter()
    validation_seed = args.seed + SEGNET_VALIDATION_SEED
    validation = render_patches(args.validation, validation_seed, config.synthetic) if args.validation else None
    net, trained = train_segnet(config, validation=validation, log=lambda line: print(line, file=sys.stderr))
    total = time.perf_counter() - t0
    data_flags = (
        f" --plain-share {args.plain_share:g}"
        + (" --plain-disturbed" if args.plain_disturbed else "")
        + f" --min-pushed {args.min_pushed} --max-pushed {args.max_pushed}"
        + f" --push-range {args.push_range:g} --shadow-share {args.shadow_share:g}"
    )
    training = {
        "command": (
            "jenga train-segnet "
            f"--seed {args.seed} --frames {args.frames} --epochs {args.epochs} --validation {args.validation}"
            + data_flags
        ),
        "config": {k: v for k, v in asdict(config).items() if k not in ("net", "synthetic")},
        "synthetic": asdict(config.synthetic),
        "final_loss": trained.losses[-1],
        "render_seconds": round(trained.render_seconds, 1),
        "train_seconds": round(trained.train_seconds, 1),
        "total_seconds": round(total, 1),
        "validation_seed": validation_seed,
        "validation_frames": args.validation,
        "validation_iou": trained.validation_iou,
        "classical_validation_iou": trained.classical_iou,
        "torch": torch.__version__,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_segnet(args.out, net, training)
    text = (
        f"wrote {args.out}: validation IoU {trained.validation_iou:.3f} (classical {trained.classical_iou:.3f}), "
        f"render {trained.render_seconds:.0f} s, train {trained.train_seconds:.0f} s, total {total:.0f} s"
    )
    return report(args, {"file": str(args.out), **training}, lambda: text)
