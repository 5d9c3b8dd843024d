"""``jenga evaluate``: resuming refused clearly; a cell folder filled, a cell checked, the
folder assembled."""

from __future__ import annotations

import json
from pathlib import Path

from tests.server.test_cli import one_json_object, run_jenga


def test_evaluate_resume_refuses_clearly(lab: Path) -> None:
    missing = run_jenga(["evaluate", "--resume", "999999"], lab)
    assert missing.returncode != 0 and "cannot resume run 999999" in missing.stderr
    mixed = run_jenga(["evaluate", "--resume", "1", "--preset", "ci"], lab)
    assert mixed.returncode != 0 and "--resume goes on with the run's own config" in mixed.stderr


def test_evaluate_fills_a_cell_folder_checks_a_cell_and_assembles_it(tmp_path: Path) -> None:
    cells = tmp_path / "cells"
    grid = ["evaluate", "--preset", "ci", "--methods", "mixture", "--attempts", "1", "--cells", str(cells)]
    proc = run_jenga([*grid, "--json"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in (cells / "cells").iterdir())
    assert names == ["mixture-10-0.json", "mixture-100-0.json", "mixture-30-0.json"]
    again = one_json_object(run_jenga([*grid, "--json"], tmp_path).stdout)
    points = again["points"]
    assert again["cells"] == 0 and isinstance(points, list)  # nothing left to run: the folder's curve
    assert [p["budget"] for p in points] == [10, 30, 100]

    committed = json.loads((cells / "cells" / "mixture-30-0.json").read_text())
    one = ["evaluate", "--preset", "ci", "--cell", "mixture:30:0", "--cells", str(cells)]
    check = run_jenga([*one, "--json"], tmp_path)
    assert check.returncode == 0, check.stderr
    doc = one_json_object(check.stdout)
    assert doc["matches_committed"] is True and doc["scores"] == committed["scores"]
    assert doc["fingerprint"] == committed["fingerprint"]
    (cells / "cells" / "mixture-30-0.json").write_text(json.dumps({**committed, "scores": [99]}))
    tampered = run_jenga(one, tmp_path)
    assert tampered.returncode == 1 and "NOT the same" in tampered.stdout

    assembling = run_jenga(["evaluate", "--assemble", str(cells), "--json"], tmp_path)
    assert assembling.returncode == 0, assembling.stderr
    assembled = one_json_object(assembling.stdout)
    assert assembled["cells"] == 3 and assembled["missing"] == 0
    assert (cells / "README.md").is_file() and (cells / "curve.png").is_file() and (cells / "curve.csv").is_file()
    bad = run_jenga(["evaluate", "--preset", "ci", "--cell", "mixture:30"], tmp_path)
    assert bad.returncode != 0 and "method:budget:attempt" in bad.stderr
