"""The ``jenga`` command line as a whole (:mod:`server.cli`): how the tests run it, its help and
its refusals of bad input. Each command group's own tests are in ``tests/server/cli/``."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from server.cli import build_parser


def run_jenga(args: list[str], data_dir: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "JENGA_DATA_DIR": str(data_dir), "MUJOCO_GL": "egl"}
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
        check=False,
    )


def one_json_object(stdout: str) -> dict[str, object]:
    lines = [line for line in stdout.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one JSON line, got {stdout!r}"
    doc = json.loads(lines[0])
    assert isinstance(doc, dict)
    return doc


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["explore", "--towers", "0"], "must be a positive integer"),
        (["render", "--camera", "ceiling"], "unknown camera"),
        (["tower", "stats", "--drift-time", "-1"], "--drift-time must be zero or more"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(tmp_path: Path, args: list[str], message: str) -> None:
    proc = run_jenga(args, tmp_path)
    assert proc.returncode == 2
    assert message in proc.stderr


def _commands(parser: argparse.ArgumentParser, prefix: str = "jenga") -> dict[str, argparse.ArgumentParser]:
    """Every command's parser (``jenga runs list``, ...), by its command line."""
    found: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found |= _commands(sub, f"{prefix} {name}") or {f"{prefix} {name}": sub}
    return found


def test_every_flag_says_what_it_means() -> None:
    commands = _commands(build_parser())
    assert len(commands) == 26  # fit-belief is the 26th
    silent = [
        f"{line} {action.dest}"
        for line, parser in commands.items()
        for action in parser._actions
        if not action.help and not isinstance(action, argparse._HelpAction)
    ]
    assert not silent, silent


def test_help_shows_the_defaults(tmp_path: Path) -> None:
    proc = run_jenga(["tower", "stats", "--help"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    shown = " ".join(proc.stdout.split())
    assert "towers to probe (default: 20)" in shown
    assert "simulated seconds left alone (0 skips) (default: 10.0)" in shown
    assert "(default: False)" not in shown and "(default: None)" not in shown
