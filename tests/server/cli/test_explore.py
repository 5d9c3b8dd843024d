"""``jenga explore``: a recorded exploration, its summary as JSON and as text."""

from __future__ import annotations

from pathlib import Path

from jenga_core.game.records import load_runs
from tests.server.test_cli import one_json_object, run_jenga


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


def test_explore_prints_a_readable_summary(tmp_path: Path) -> None:
    proc = run_jenga(["explore", "--max-pushes", "1"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "pushes 1" in proc.stdout
    assert "movable fraction" in proc.stdout
