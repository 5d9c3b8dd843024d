"""``jenga runs``: what the trial database holds."""

from __future__ import annotations

from pathlib import Path

from tests.server.test_cli import run_jenga


def test_runs_show_of_an_unknown_run_is_refused(tmp_path: Path) -> None:
    proc = run_jenga(["runs", "show", "99"], tmp_path)
    assert proc.returncode == 2
    assert "no run with id 99" in proc.stderr
