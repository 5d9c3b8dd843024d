"""The ``jenga`` command line, one module per command group.

Every command that prints figures takes ``--json`` and then prints exactly one JSON object on
stdout; progress bars and messages go to stderr. Settings come from ``JENGA_`` environment
variables (:mod:`server.settings`). The commands import what they run inside themselves:
MuJoCo reads ``MUJOCO_GL`` when first imported, and ``jenga --help`` should not pay for
importing the science stack.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from server.cli import bench, db, evaluate, explore, figures, play, runs, science, serve, soak, tower, train
from server.cli._common import HelpFormatter

GROUPS = (explore, serve, runs, db, tower, soak, bench, science, evaluate, figures, train, play)
"""The modules whose ``add_commands`` make the subcommands, in the order ``jenga --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jenga", description="Jenga Lab: see, feel, act.", formatter_class=HelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for module in GROUPS:
        module.add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "drift_time", 0.0) < 0:
        parser.error("--drift-time must be zero or more")
    result: int = args.func(args)
    return result
