"""A really full disk, not a simulated one: each part of full_disk.py runs on a small tmpfs of its
own, mounted in a user and mount namespace (``unshare``), that a filler file fills to the last
block. The trial database, model files, a model folder, figures and a running server's job then
meet the kernel's own ENOSPC. What must hold: a clear StoreUnavailable (the job fails saying what
to do), nothing half-written under a real name, everything committed reads back, SQLite's
integrity check passes, and writes go on once there is room.

The namespace needs unprivileged user namespaces (or root); where the kernel refuses them the test
is skipped with its reason, and test_unavailable.py's simulated refusals still run."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[3]
SIZE = "6m"
TIMEOUT_S = 600


def _namespace_refusal() -> str | None:
    if shutil.which("unshare") is None:
        return "no unshare command (util-linux)"
    try:
        probe = subprocess.run(
            ["unshare", "--user", "--map-root-user", "--mount", "true"],
            check=False,
            capture_output=True,
            text=True,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unshare failed: {exc}"
    return None if probe.returncode == 0 else f"user namespaces refused here: {probe.stderr.strip()}"


REFUSAL = _namespace_refusal()
pytestmark = pytest.mark.skipif(REFUSAL is not None, reason=f"needs a mount namespace: {REFUSAL}")


def _run(part: str, tmp_path: Path) -> dict[str, Any]:
    where = tmp_path / "disk"
    where.mkdir()
    script = f'mount -t tmpfs -o size={SIZE} tmpfs "$1" && exec "$2" -m tests.jenga_core.store.full_disk "$1" "$3"'
    done = subprocess.run(
        ["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", script, "sh", str(where), sys.executable, part],
        check=False,
        cwd=ROOT,
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    out: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


def test_the_database_on_a_full_disk_refuses_clearly_keeps_what_it_committed_and_stays_intact(tmp_path: Path) -> None:
    seen = _run("store", tmp_path)
    assert seen["refused"] is not None, f"the disk never refused in {seen['attempts']} appends"
    kind, message = seen["refused"]
    assert kind == "StoreUnavailable" and "free disk space" in message and "full" in message.lower()
    # every push committed before the refusal reads back, the refused one left nothing
    assert seen["kept"] == seen["committed_before_refusal"] == seen["states_read"] >= 100
    assert seen["integrity_full"] == "ok" and seen["integrity_after"] == "ok"
    assert seen["after_room_again"] == seen["kept"] + 7


def test_model_files_folders_and_figures_on_a_full_disk_are_refused_whole(tmp_path: Path) -> None:
    seen = _run("files", tmp_path)
    for what in ("model_file", "model_folder", "figure", "overwrite"):
        assert seen[what] is not None, f"{what}: the write went through on a full disk"
        kind, message = seen[what]
        assert kind == "DiskUnavailable" and "No space left on device" in message, (what, message)
        assert "staging" not in message and message.count("cannot be written") == 1, message
    assert seen["left"] == ["notes.txt"], f"half-written files left behind: {seen['left']}"
    assert seen["old_text"] == "old"  # a refused overwrite keeps the old file
    assert seen["saved_after"] == ["concepts.json", "dynamics.npz", "manifest.json"] and seen["reloaded"]


def test_a_job_whose_disk_fills_fails_saying_why_and_loses_nothing_committed(tmp_path: Path) -> None:
    seen = _run("server", tmp_path)
    assert seen["ended"] and seen["status"] == "failed", seen
    assert "StoreUnavailable" in seen["error"] and "free disk space" in seen["error"]
    assert seen["samples_api"] == 200 and seen["samples_read"] == seen["samples_counted"] > 0
    assert seen["run_status"] in ("failed", "running")  # closing it may itself not fit on the disk
    assert seen["integrity_full"] == "ok" and seen["integrity_after"] == "ok"
    assert seen["session"] == "idle" and seen["again"] == "finished"
