"""The learning commands end to end: explore -> concepts -> train -> play -> table1, all recorded."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from jenga_core.robot.calibrate import DriverCalibration
from tests.server.test_cli import one_json_object, run_jenga


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data folder with one short exploration (one tower, 8 pushes)."""
    data = tmp_path_factory.mktemp("lab")
    proc = run_jenga(["explore", "--towers", "1", "--seed", "5", "--max-pushes", "8", "--json"], data)
    assert proc.returncode == 0, proc.stderr
    return data


def test_train_records_a_training_run_with_its_model_files(lab: Path) -> None:
    proc = run_jenga(["train", "--iterations", "300", "--json"], lab)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    run_id = doc["run_id"]
    model = Path(str(doc["model"]))
    assert {p.name for p in model.iterdir()} == {"concepts.json", "dynamics.npz", "manifest.json"}
    counts = doc["concept_counts"]
    assert isinstance(counts, dict) and sum(counts.values()) == doc["samples"]
    shown = one_json_object(run_jenga(["runs", "show", str(run_id), "--json"], lab).stdout)
    assert shown["kind"] == "training" and shown["status"] == "finished"

    played = run_jenga(
        [
            *("play", "--model", str(run_id), "--towers", "1", "--max-pushes", "2"),
            *("--no-expected-max", "--inference", "hmm", "--json"),
        ],
        lab,
    )
    assert played.returncode == 0, played.stderr
    game = one_json_object(played.stdout)
    table = game["table1"]
    assert isinstance(table, dict)
    assert table["all"]["push_tries"] == 2
    scores = game["scores"]
    assert isinstance(scores, list) and len(scores) == 1
    assert 0 <= scores[0] <= table["all"]["place_successes"] <= table["all"]["push_successes"]
    counted = one_json_object(run_jenga(["table1", "--runs", str(game["run_id"]), "--json"], lab).stdout)
    assert counted["all"] == table["all"]


def test_train_refuses_a_budget_larger_than_the_data(lab: Path) -> None:
    proc = run_jenga(["train", "--samples", "100000", "--json"], lab)
    assert proc.returncode != 0
    assert "asked for" in proc.stderr


def test_play_refuses_an_unknown_model(lab: Path) -> None:
    proc = run_jenga(["play", "--model", "no/such/folder", "--json"], lab)
    assert proc.returncode != 0
    assert "neither a training run id nor a model folder" in proc.stderr


def test_concepts_prints_the_consistency_and_writes_figure_3(lab: Path) -> None:
    proc = run_jenga(["concepts", "--repeats", "3", "--json"], lab)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    assert doc["repeats"] == 3
    assert Path(str(doc["figure"])).read_bytes()[:4] == b"\x89PNG"
    found = {c["concept"]: c["found"] for c in doc["concepts"]}  # type: ignore[attr-defined]
    assert found["no block"] == 3  # every push starts out of contact


def test_evaluate_resume_refuses_clearly(lab: Path) -> None:
    missing = run_jenga(["evaluate", "--resume", "999999"], lab)
    assert missing.returncode != 0 and "cannot resume run 999999" in missing.stderr
    mixed = run_jenga(["evaluate", "--resume", "1", "--preset", "ci"], lab)
    assert mixed.returncode != 0 and "--resume goes on with the run's own config" in mixed.stderr


def test_play_through_the_robot_driver_records_a_robot_run(lab: Path) -> None:
    args = ["play", "--model", "shipped", "--towers", "1", "--max-pushes", "2", "--no-expected-max", "--json"]
    played = run_jenga([*args, "--robot"], lab)
    assert played.returncode == 0, played.stderr
    game = one_json_object(played.stdout)
    shown = one_json_object(run_jenga(["runs", "show", str(game["run_id"]), "--json"], lab).stdout)
    assert shown["session"] == "robot" and shown["status"] == "finished"
    params = shown["params"]
    assert isinstance(params, dict) and params["driver"] == "emulated" and params["observation"] == "driver"
    table = game["table1"]
    assert isinstance(table, dict) and table["all"]["push_tries"] == 2
    unknown = run_jenga([*args, "--robot", "no-such-rig"], lab)
    assert unknown.returncode != 0 and "no-such-rig" in unknown.stderr


def test_calibrate_measures_a_driver_and_writes_the_file_its_games_read(
    lab: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("JENGA_ROBOT_CALIBRATION_DIR", str(lab / "calibration"))
    out = lab / "calibration" / "emulated.json"
    args = ["calibrate", "--robot", "emulated", "--towers", "999", "--steps", "2", "--out", str(out), "--json"]
    done = run_jenga(args, lab)
    assert done.returncode == 0, done.stderr
    doc = one_json_object(done.stdout)
    assert doc["file"] == str(out) and doc["towers"] == [999] and doc["driver"] == "emulated"
    samples, pushes = doc["samples"], doc["pushes"]
    assert isinstance(samples, int) and isinstance(pushes, int)
    assert DriverCalibration.load(out).samples == samples >= 2 * pushes > 0
    out.write_text("{not json")  # a corrupt calibration is redone (at the setting's place), not refused
    redone = run_jenga([a for a in args if a not in ("--out", str(out))], lab)
    assert redone.returncode == 0, redone.stderr
    assert one_json_object(redone.stdout)["file"] == str(out) and DriverCalibration.load(out).samples == samples
    unknown = run_jenga(["calibrate", "--robot", "no-such-rig", "--json"], lab)
    assert unknown.returncode != 0 and "no-such-rig" in unknown.stderr and not unknown.stdout


def test_play_with_the_oracle_as_player_and_as_ceiling(lab: Path) -> None:
    oracle = run_jenga(["play", "--model", "oracle", "--towers", "1", "--max-pushes", "2", "--json"], lab)
    assert oracle.returncode == 0, oracle.stderr
    doc = one_json_object(oracle.stdout)
    assert doc["model"] == "oracle"
    assert doc["scores"] == [2.0], "every turn it keeps is a block placed"
    shown = one_json_object(run_jenga(["runs", "show", str(doc["run_id"]), "--json"], lab).stdout)
    params = shown["params"]
    assert isinstance(params, dict) and params["player"] == "oracle" and params["model"] == "oracle"

    args = ["play", "--model", "exploration", "--towers", "1", "--max-pushes", "2", "--oracle", "--json"]
    explored = one_json_object(run_jenga(args, lab).stdout)
    assert explored["oracle_max"] == [2], "the oracle plays the same game, the same push budget"
    assert explored["fraction_of_oracle"] == explored["scores"][0] / 2  # type: ignore[index]
    refused = run_jenga(["play", "--model", "oracle", "--robot"], lab)
    assert refused.returncode != 0 and "simulated towers" in refused.stderr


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
