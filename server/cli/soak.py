"""``jenga soak`` (``make soak``): sessions exploring side by side for minutes under clients
reading the API and the event streams (:mod:`server.ops.soak`)."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

from server.cli._common import command, in_scratch, json_flag, positive_int, prepare_gl, report

if TYPE_CHECKING:
    from server.ops.soak import SoakReading, SoakResult


def add_commands(sub: Any) -> None:
    p = command(sub, "soak", "sessions exploring side by side under clients reading the API and streams", cmd_soak)
    p.add_argument("--sessions", type=positive_int, default=4, help="sessions exploring back to back")
    p.add_argument("--clients", type=positive_int, default=20, help="clients reading the API and the streams")
    p.add_argument("--minutes", type=float, default=10.0, help="how long the soak runs")
    p.add_argument("--keep-jobs", type=positive_int, default=10, help="ended jobs the lab holds (JENGA_KEEP_JOBS)")
    p.add_argument("--max-pushes", type=positive_int, default=None, help="each exploration job stops after this many")
    json_flag(p)


def _soak_progress(reading: SoakReading) -> None:
    print(
        f"  {reading.seconds / 60:6.1f} min  {reading.rss_mb:7.1f} MB  {reading.samples} samples,"
        f" {reading.jobs_ended} jobs ended, {reading.requests} requests, {reading.errors} errors",
        file=sys.stderr,
        flush=True,
    )


def cmd_soak(args: argparse.Namespace) -> int:
    prepare_gl()
    from dataclasses import asdict

    from server.ops.memory import allocator
    from server.ops.soak import soak

    print(
        f"jenga soak: {args.sessions} sessions exploring, {args.clients} clients, {args.minutes:g} min,"
        f" {args.keep_jobs} ended jobs held, allocator {allocator()}",
        file=sys.stderr,
    )
    result = in_scratch(
        "jenga-soak-",
        lambda tmp: soak(
            tmp,
            sessions=args.sessions,
            clients=args.clients,
            seconds=60 * args.minutes,
            keep_jobs=args.keep_jobs,
            max_pushes=args.max_pushes,
            progress=_soak_progress,
        ),
    )
    doc = {
        **asdict(result),
        "memory_settled": result.memory_settled,
        "growth_mb_per_minute": result.growth_mb_per_minute,
    }
    code = 0 if result.errors == 0 and result.samples_lost == 0 else 1
    return report(args, doc, lambda: _soak_text(result), code)


def _soak_text(result: SoakResult) -> str:
    mem = result.rss_mb
    growth = ", ".join(f"{g:+.1f}" for g in result.growth_mb_per_minute)
    return "\n".join(
        [
            f"  throughput     {result.samples_per_second:.1f} samples/s over {result.seconds:.0f} s",
            "  per session    " + ", ".join(f"{r:.1f}" for r in result.per_session_samples_per_second) + " samples/s",
            f"  jobs           {result.jobs_finished} finished, {result.jobs_failed} failed",
            f"  clients        {result.requests} requests, {result.stream_drops} streams dropped mid-way",
            f"  errors         {result.errors}" + (f" e.g. {result.error_examples[0]}" if result.errors else ""),
            f"  samples lost   {result.samples_lost}",
            f"  memory         {mem[0]:.0f} MB -> {mem[(len(mem) - 1) * 2 // 3]:.0f} -> {mem[-2]:.0f} MB"
            f" ({'settled' if result.memory_settled else 'still growing'}),"
            f" {mem[-1]:.0f} MB once the jobs were cancelled",
            f"  growth         {growth} MB a minute over each third (allocator {result.allocator})",
        ]
    )
