"""``jenga tower stats`` and ``jenga render``: random towers as built, probed and drawn."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from server.cli._common import BarMonitor, command, group, json_flag, positive_int, prepare_gl, report
from server.settings import get_settings

MOVABLE_TARGET = 0.47
"""The paper's movable fraction of a tower's blocks, which ``jenga tower stats`` is held to ..."""
MOVABLE_TOLERANCE = 0.05
"""... give or take this much."""
MAX_DRIFT_MM = 0.2
"""A tower left alone drifts less than this (mm) over ``--drift-time``."""


def add_commands(sub: Any) -> None:
    tower = group(sub, "tower", "tower statistics")
    p = command(tower, "stats", "movable fraction and standing drift of random towers", cmd_tower_stats)
    p.add_argument("--towers", type=positive_int, default=20, help="towers to probe")
    p.add_argument("--seed", type=int, default=0, help="seed of the first tower (then seed + 1, ...)")
    p.add_argument("--workers", type=positive_int, default=1, help="towers probed side by side")
    p.add_argument("--drift-time", type=float, default=10.0, help="simulated seconds left alone (0 skips)")
    p.add_argument("--blocks", action="store_true", help="with --json: every block's probe too")
    json_flag(p)

    p = command(sub, "render", "write a PNG of a tower", cmd_render)
    p.add_argument("--seed", type=int, default=0, help="the tower")
    p.add_argument("--camera", default="corner", help="front, corner or rig (the rig camera's view)")
    p.add_argument("--width", type=positive_int, default=640, help="pixels")
    p.add_argument("--height", type=positive_int, default=480, help="pixels")
    p.add_argument("--settle", type=float, default=1.0, help="simulated seconds to settle first")
    p.add_argument(
        "--out", type=Path, default=None, help="the PNG (default: JENGA_DATA_DIR/renders/tower_seed<seed>_<camera>.png)"
    )
    json_flag(p)


def cmd_tower_stats(args: argparse.Namespace) -> int:
    prepare_gl()
    import numpy as np

    from jenga_core.experiments.monitor import run_in_order
    from jenga_core.game.movability import ProbeConfig, TowerStats, probe_tower

    config = ProbeConfig(drift_time=args.drift_time)
    seeds = list(range(args.seed, args.seed + args.towers))
    monitor = BarMonitor("probing towers")
    monitor.opened(0, args.towers, "tower")
    try:
        stats: list[TowerStats] = run_in_order(lambda s: probe_tower(s, config), seeds, args.workers, monitor)
    finally:
        monitor.close()
    fractions = np.array([s.movable_fraction for s in stats])
    drifts = np.array([s.drift for s in stats])
    by_layer = np.zeros(config.tower.layers - config.tower.untouchable_top_layers)
    for s in stats:
        for b in s.blocks:
            by_layer[b.layer] += b.movable
    by_layer /= 3 * len(stats)
    overall = {
        "towers": len(stats),
        "movable_fraction": float(fractions.mean()),
        "movable_fraction_sd": float(fractions.std(ddof=1)) if len(stats) > 1 else 0.0,
        "movable_blocks_per_tower": float(fractions.mean() * len(stats[0].blocks)),
        "target": {"movable_fraction": MOVABLE_TARGET, "tolerance": MOVABLE_TOLERANCE, "max_drift_mm": MAX_DRIFT_MM},
        "unloaded_fraction": float(np.mean([s.unloaded_fraction for s in stats])),
        "drift_max_mm": float(np.nanmax(drifts) * 1e3) if np.isfinite(drifts).any() else None,
        "drift_time_s": config.drift_time,
        "movable_fraction_by_layer": by_layer.tolist(),
        "samples": int(sum(s.samples for s in stats)),
        "wall_time_s": float(sum(s.wall_time for s in stats)),
    }
    per_tower = [
        {
            "seed": s.seed,
            "movable_fraction": s.movable_fraction,
            "movable_blocks": int(sum(b.movable for b in s.blocks)),
            "unloaded_fraction": s.unloaded_fraction,
            "drift_mm": s.drift * 1e3,
        }
        for s in stats
    ]
    doc: dict[str, Any] = {"overall": overall, "towers": per_tower}
    if args.blocks:
        doc["blocks"] = {str(s.seed): [asdict(b) for b in s.blocks] for s in stats}
    return report(args, doc, lambda: _stats_text(overall, per_tower))


def _stats_text(overall: dict[str, Any], per_tower: list[dict[str, Any]]) -> str:
    lines = [f"{'seed':>6} {'movable':>8} {'blocks':>7} {'unloaded':>9} {'drift mm':>9}"]
    lines += [
        f"{row['seed']:>6} {row['movable_fraction']:>8.3f} {row['movable_blocks']:>7d}"
        f" {row['unloaded_fraction']:>9.3f} {row['drift_mm']:>9.4f}"
        for row in per_tower
    ]
    lines.append(
        f"overall: movable {overall['movable_fraction']:.3f} +/- {overall['movable_fraction_sd']:.3f} "
        f"(target {MOVABLE_TARGET} +/- {MOVABLE_TOLERANCE}) over {overall['towers']} towers; "
        f"max drift {overall['drift_max_mm']} mm over {overall['drift_time_s']:g} s (limit {MAX_DRIFT_MM} mm)"
    )
    lines.append(
        "movable by layer (bottom first): " + " ".join(f"{v:.2f}" for v in overall["movable_fraction_by_layer"])
    )
    return "\n".join(lines)


def cmd_render(args: argparse.Namespace) -> int:
    prepare_gl()
    import cv2

    from jenga_core.sim.blocks import TowerSpec
    from jenga_core.sim.render import CAMERAS, render
    from jenga_core.sim.tower import TowerSim

    if args.camera not in CAMERAS:
        print(f"jenga render: unknown camera {args.camera!r}; choose one of {', '.join(CAMERAS)}", file=sys.stderr)
        return 2
    sim = TowerSim(TowerSpec.sample(args.seed), settle_time=args.settle)
    image = render(sim, args.camera, args.width, args.height)
    out = Path(args.out or get_settings().renders_dir / f"tower_seed{args.seed}_{args.camera}.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), image[:, :, ::-1]):
        print(f"jenga render: could not write {out}", file=sys.stderr)
        return 1
    doc = {"png": str(out), "seed": args.seed, "camera": args.camera, "width": args.width, "height": args.height}
    text = f"wrote {out} ({args.width}x{args.height}, camera {args.camera}, tower seed {args.seed})"
    return report(args, doc, lambda: text)
