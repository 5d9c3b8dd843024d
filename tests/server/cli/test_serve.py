"""``jenga serve``: the lab on loopback, and a taken port refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx

from server.serving import bound_socket
from tests.server.test_cli import run_jenga


def test_serve_binds_loopback_answers_and_refuses_a_taken_port(tmp_path: Path) -> None:
    taken = bound_socket("127.0.0.1", 0)
    port = taken.getsockname()[1]
    proc = run_jenga(["serve", "--port", str(port)], tmp_path)
    assert proc.returncode != 0 and f"cannot bind 127.0.0.1:{port}" in proc.stderr
    taken.close()

    env = {**os.environ, "JENGA_DATA_DIR": str(tmp_path), "MUJOCO_GL": "egl", "JENGA_VIEWERS": "false"}
    server = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port)],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        assert server.stderr is not None
        seen = []
        for line in server.stderr:  # bounded by the server's own start; it prints when ready
            seen.append(line)
            if "Application startup complete" in line or len(seen) > 200:
                break
        assert any("Application startup complete" in line for line in seen), "".join(seen)
        assert any(f"http://127.0.0.1:{port}" in line for line in seen)
        lab = httpx.get(f"http://127.0.0.1:{port}/api/v1/lab", timeout=10).json()
        assert lab["concepts"][0] == "no block" and lab["viser_url"] is None
    finally:
        server.send_signal(signal.SIGINT)
        code = server.wait(timeout=60)
    # uvicorn shuts the app down, then re-raises the interrupt it caught
    assert code in (0, -signal.SIGINT)
    assert server.stderr is not None and "Application shutdown complete" in server.stderr.read()
