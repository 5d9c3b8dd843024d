from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from jenga_core.game.records import load_runs
from server.serving import bound_socket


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


def test_explore_records_into_the_database_and_prints_one_json_object(tmp_path: Path) -> None:
    out = tmp_path / "copy.json.gz"
    args = ["explore", "--towers", "1", "--seed", "3", "--max-pushes", "3", "--out", str(out), "--json"]
    proc = run_jenga(args, tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    assert doc["pushes"] == 3
    assert doc["terminations"] == {"push_budget": 1}
    run_id = doc["run_id"]
    assert isinstance(run_id, int)
    assert (tmp_path / "jenga.db").exists()
    shown = run_jenga(["runs", "show", str(run_id), "--json"], tmp_path)
    assert shown.returncode == 0, shown.stderr
    info = one_json_object(shown.stdout)
    assert info["status"] == "finished"
    assert info["kind"] == "exploration"
    assert info["samples"] == doc["samples"]
    assert info["seed"] == 3
    listed = one_json_object(run_jenga(["runs", "list", "--kind", "exploration", "--json"], tmp_path).stdout)
    listed_runs = listed["runs"]
    assert isinstance(listed_runs, list)
    assert [r["id"] for r in listed_runs] == [run_id]
    runs, meta = load_runs(out)
    assert meta["run_id"] == run_id
    assert sum(len(p.samples) for p in runs[0].pushes) == doc["samples"]


def test_runs_show_of_an_unknown_run_is_refused(tmp_path: Path) -> None:
    proc = run_jenga(["runs", "show", "99"], tmp_path)
    assert proc.returncode == 2
    assert "no run with id 99" in proc.stderr


def test_db_upgrade_creates_the_schema(tmp_path: Path) -> None:
    doc = one_json_object(run_jenga(["db", "upgrade", "--json"], tmp_path).stdout)
    assert doc["from"] is None
    assert doc["to"] == doc["head"]
    again = one_json_object(run_jenga(["db", "upgrade", "--json"], tmp_path).stdout)
    assert again["from"] == again["to"] == doc["head"]


def test_explore_prints_a_readable_summary(tmp_path: Path) -> None:
    proc = run_jenga(["explore", "--max-pushes", "1"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "pushes 1" in proc.stdout
    assert "movable fraction" in proc.stdout


def test_render_writes_a_png_of_the_tower(tmp_path: Path) -> None:
    out = tmp_path / "tower.png"
    proc = run_jenga(["render", "--seed", "2", "--settle", "0.1", "--out", str(out), "--json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    assert doc["png"] == str(out)
    image = cv2.imread(str(out))
    assert image is not None
    assert image.shape == (480, 640, 3)
    # The tower (wood colour: red above blue) fills part of the picture, not all of it.
    wood = (image[:, :, 2].astype(int) - image[:, :, 0].astype(int)) > 40
    assert 0.02 < float(np.mean(wood)) < 0.5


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


def test_tower_stats_json_reports_per_tower_and_overall(tmp_path: Path) -> None:
    proc = run_jenga(["tower", "stats", "--towers", "1", "--seed", "4", "--drift-time", "0.5", "--json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    overall = doc["overall"]
    assert isinstance(overall, dict)
    towers = doc["towers"]
    assert isinstance(towers, list) and len(towers) == 1
    assert towers[0]["seed"] == 4
    assert overall["movable_fraction"] == towers[0]["movable_fraction"]
    assert 0.2 < float(overall["movable_fraction"]) < 0.7
    assert float(overall["drift_max_mm"]) < 0.2


def test_bench_store_prints_its_figures(tmp_path: Path) -> None:
    proc = run_jenga(["bench", "store", "--samples", "900", "--runs", "200", "--json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    assert doc["samples"] == 900
    assert doc["read_samples"] == 900
    assert doc["runs"] == 201
    for key in ("insert_samples_per_second", "read_seconds", "list_ms_median", "list_ms_p95"):
        assert float(str(doc[key])) > 0
    assert list(tmp_path.iterdir()) == [], "the benchmark cleans up its database"


def test_bench_perception_prints_pose_errors_per_segmenter(tmp_path: Path) -> None:
    proc = run_jenga(["bench", "perception", "--pushes", "1", "--steps", "8", "--offsets", "0,4", "--json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    assert doc["pushes"] == 2 and doc["frames"] == 16 and doc["offsets_mm"] == [0.0, 4.0]  # one block, twice
    figures = doc["figures"]
    assert isinstance(figures, dict) and set(figures) == {"ground truth", "classical", "segnet"}
    exact = figures["ground truth"]
    assert exact["push_iou"] == 1.0 and exact["all_mm"] < 2.0  # exact masks: the tracker alone
    assert exact["lost_pushes"] == 0 and exact["worst_end_mm"] < 5.0 and exact["camera_only_all_mm"] < 2.0
    bad = run_jenga(["bench", "perception", "--offsets", "0,x"], tmp_path)
    assert bad.returncode == 2 and "--offsets" in bad.stderr
    assert 0.0 < figures["classical"]["push_iou"] < 1.0 and figures["classical"]["ms_per_frame"] > 0
    assert figures["segnet"]["push_iou"] > figures["classical"]["push_iou"]  # the shipped weights earn their place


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
