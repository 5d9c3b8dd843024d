"""``jenga explore``: the base exploration policy on random towers, recorded as a run."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.cli._common import BarMonitor, command, json_flag, open_store, positive_int, prepare_gl, report
from server.settings import get_settings
from server.version import code_version

if TYPE_CHECKING:
    from jenga_core.game.records import RunSummary


def add_commands(sub: Any) -> None:
    p = command(sub, "explore", "run the base exploration policy on random towers", cmd_explore)
    p.add_argument("--towers", type=positive_int, default=1, help="random towers to explore")
    p.add_argument("--seed", type=int, default=0, help="the run's seed (its towers' seeds are drawn from it)")
    p.add_argument("--workers", type=positive_int, default=1, help="towers simulated side by side")
    p.add_argument("--max-pushes", type=positive_int, default=None, help="stop each tower after this many pushes")
    p.add_argument("--out", type=Path, default=None, help="also write a run file (.json.gz)")
    json_flag(p)


def cmd_explore(args: argparse.Namespace) -> int:
    prepare_gl()
    from jenga_core.experiments.explore import Exploration, ExploreRequest
    from jenga_core.game.records import save_runs, summarize

    try:
        request = ExploreRequest(towers=args.towers, seed=args.seed, max_pushes=args.max_pushes, workers=args.workers)
    except ValueError as exc:
        raise SystemExit(f"jenga: {exc}") from exc
    seeds = request.tower_seeds
    params = request.params()
    store = open_store()
    exploration = Exploration(store, request)
    run_id = exploration.open(code_version=code_version())
    print(f"run {run_id}: exploring {args.towers} tower(s) from seed {args.seed}", file=sys.stderr)
    monitor = BarMonitor("exploring")
    try:
        runs = exploration.run(monitor)
    finally:
        monitor.close()
    summary = summarize(runs)
    if args.out is not None:
        save_runs(Path(args.out), runs, {"run_id": run_id, **params})
    doc = {"run_id": run_id, "database": get_settings().database, "seed": args.seed, "tower_seeds": seeds}
    doc |= asdict(summary)
    if args.out is not None:
        doc["run_file"] = str(args.out)
    return report(args, doc, lambda: _explore_text(run_id, args.seed, summary))


def _explore_text(run_id: int, seed: int, summary: RunSummary) -> str:
    return "\n".join(
        [
            f"run {run_id}: explored {summary.towers} tower(s) from seed {seed}",
            f"  pushes {summary.pushes}, samples {summary.samples}",
            f"  extractions {summary.extractions_placed} placed of {summary.extractions_tried} tried",
            f"  push ends {summary.push_ends}",
            f"  terminations {summary.terminations}",
            f"  movable fraction {summary.movable_fraction:.3f} (pushes moving their block 15 mm)",
            f"  {summary.samples_per_second:.1f} samples/s over {summary.wall_time:.1f} s",
        ]
    )
