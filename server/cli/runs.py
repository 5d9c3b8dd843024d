"""``jenga runs list`` and ``jenga runs show``: what the trial database holds."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jenga_core.store.param_filter import parse_param_filter
from server.cli._common import command, group, json_flag, open_store, positive_int, report

if TYPE_CHECKING:
    from jenga_core.store.run_info import RunInfo

PARAM_SHOWN = 100
"""Characters of a parameter's JSON that ``jenga runs show`` prints (the rest is cut to ``...``)."""


def add_commands(sub: Any) -> None:
    runs = group(sub, "runs", "runs in the trial database")
    p = command(runs, "list", "runs, newest first", cmd_runs_list)
    p.add_argument("--kind", choices=["exploration", "training", "game", "evaluation"], help="only runs of this kind")
    p.add_argument(
        "--status",
        choices=["queued", "running", "finished", "failed", "cancelled", "interrupted"],
        help="only runs in this state",
    )
    p.add_argument(
        "--param",
        type=_parse_param,
        action="append",
        help="only runs with this parameter: KEY=VALUE (JSON value), repeatable",
    )
    p.add_argument("--limit", type=positive_int, default=20, help="runs a page")
    p.add_argument("--offset", type=int, default=0, help="runs skipped before the page")
    json_flag(p)
    p = command(runs, "show", "one run", cmd_runs_show)
    p.add_argument("id", type=int, help="the run's id")
    p.add_argument("--parquet", type=Path, default=None, help="export the run's samples to this Parquet file")
    json_flag(p)


def _parse_param(text: str) -> tuple[str, Any]:
    try:
        return parse_param_filter(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _run_doc(info: RunInfo) -> dict[str, Any]:
    doc = asdict(info)
    for key in ("created_at", "started_at", "ended_at"):
        doc[key] = None if doc[key] is None else doc[key].isoformat()
    for key in ("kind", "status", "session"):
        doc[key] = doc[key].value
    return doc


def cmd_runs_list(args: argparse.Namespace) -> int:
    from jenga_core.store.schema import RunKind, RunStatus

    store = open_store()
    runs = store.list_runs(
        kind=RunKind(args.kind) if args.kind else None,
        status=RunStatus(args.status) if args.status else None,
        params=dict(args.param or []),
        limit=args.limit,
        offset=args.offset,
    )
    doc = {"runs": [_run_doc(r) for r in runs], "limit": args.limit, "offset": args.offset}
    return report(args, doc, lambda: _list_text(runs))


def _list_text(runs: list[RunInfo]) -> str:
    if not runs:
        return "no runs"
    lines = [f"{'id':>6}  {'kind':<12} {'status':<12} {'seed':>6}  {'created (UTC)':<20} experiment"]
    for r in runs:
        created = r.created_at.strftime("%Y-%m-%d %H:%M:%S")
        lines.append(f"{r.id:>6}  {r.kind.value:<12} {r.status.value:<12} {r.seed!s:>6}  {created:<20} {r.experiment}")
    return "\n".join(lines)


def cmd_runs_show(args: argparse.Namespace) -> int:
    from jenga_core.store.errors import UnknownRunError

    store = open_store()
    try:
        info = store.get_run(args.id)
    except UnknownRunError as exc:
        print(f"jenga runs show: {exc}", file=sys.stderr)
        return 2
    n_samples = store.count_samples(args.id)
    doc = _run_doc(info) | {"samples": n_samples}
    parquet = None if args.parquet is None else str(store.export_parquet(args.id, Path(args.parquet)))
    if parquet is not None:
        doc["parquet"] = parquet
    return report(args, doc, lambda: _show_text(info, n_samples, parquet))


def _show_text(info: RunInfo, n_samples: int, parquet: str | None) -> str:
    lines = [
        f"run {info.id} ({info.kind.value}, {info.status.value}), experiment {info.experiment!r}",
        f"  seed {info.seed}, session {info.session.value}, code {info.code_version}",
        f"  created {info.created_at:%Y-%m-%d %H:%M:%S}, ended {info.ended_at or '-'}",
        f"  samples {n_samples}",
    ]
    if info.error:
        lines.append(f"  error: {info.error}")
    for key, value in sorted(info.params.items()):
        text = json.dumps(value)
        lines.append(f"  param {key} = {text[:PARAM_SHOWN]}{'...' if len(text) > PARAM_SHOWN else ''}")
    if parquet is not None:
        lines.append(f"  samples written to {parquet}")
    return "\n".join(lines)
