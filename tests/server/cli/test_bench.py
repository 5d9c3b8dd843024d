"""``jenga bench``: the store's and perception's figures; and ``jenga bench streams``, whose
clients, in a process of their own, follow a session's event stream: every one of them gets
every sample the job streamed while they followed, and the rates are measured (their figures
are the bench's, not asserted here)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.server.test_cli import one_json_object, run_jenga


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


def test_bench_streams_measures_the_rate_and_loses_no_sample(tmp_path: Path) -> None:
    done = run_jenga(["bench", "streams", "--clients", "4", "--window", "2", "--json"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    doc = one_json_object(done.stdout)
    assert doc["clients"] == 4
    assert isinstance(doc["streamed"], int) and doc["streamed"] > 0, "the job streamed samples in the window"
    assert doc["received"] == [doc["streamed"]] * 4, "every client got every sample of the window"
    assert doc["lossless"] is True
    control = doc["control"]
    assert isinstance(control, list) and len(control) == 3 and all(r > 0 for r in control), "the control lab explored"
    kept = doc["kept_rate"]
    assert isinstance(kept, float) and kept == pytest.approx(doc["crowded"] / control[1])
    for key in ("before", "crowded", "after"):
        rate = doc[key]
        assert isinstance(rate, float) and rate > 0, key
    lab, crowd = doc["server_cores"], doc["crowd_cores"]
    assert isinstance(lab, list) and len(lab) == 3 and all(isinstance(c, float) and 0 < c < 64 for c in lab)
    assert isinstance(crowd, float) and 0 < crowd < 64, "the clients used some CPU"
    assert list(tmp_path.glob("jenga-bench-streams-*")) == [], "its lab folder is removed"
