"""``jenga tower stats`` and ``jenga render``."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tests.server.test_cli import one_json_object, run_jenga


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
