"""``jenga play`` with a model, the oracle or the exploration policy, through the robot
driver; and ``jenga calibrate``."""

from __future__ import annotations

import shutil
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pytest

from jenga_core.game.belief_choice import BeliefChoiceConfig
from jenga_core.robot.calibrate import DriverCalibration
from tests.server.test_cli import one_json_object, run_jenga

SHIPPED = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"


def test_play_refuses_an_unknown_model(lab: Path) -> None:
    proc = run_jenga(["play", "--model", "no/such/folder", "--json"], lab)
    assert proc.returncode != 0
    assert "neither a training run id nor a model folder" in proc.stderr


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


def test_fit_belief_then_play_choosing_by_it(lab: Path) -> None:
    listed: Any = one_json_object(run_jenga(["runs", "list", "--json"], lab).stdout)["runs"]
    explored = [r["id"] for r in listed if r["kind"] == "exploration"]
    model = lab / "belief-model"
    shutil.copytree(SHIPPED, model)
    (model / "tower_belief.json").unlink()
    args = ["play", "--model", str(model), "--towers", "1", "--max-pushes", "3", "--no-expected-max"]
    missing = run_jenga([*args, "--choice", "belief", "--json"], lab)
    assert missing.returncode != 0 and "jenga fit-belief" in missing.stderr
    fitted = run_jenga(["fit-belief", "--runs", *map(str, explored), "--out", str(model), "--json"], lab)
    assert fitted.returncode == 0, fitted.stderr
    doc: Any = one_json_object(fitted.stdout)
    assert doc["path"] == str(model / "tower_belief.json") and 0 < doc["pushes_seen"] <= 8
    assert len(doc["p_loose"]) == len(doc["probs"]) and len(doc["patterns"]) == 8
    played = run_jenga([*args, "--choice", "belief", "--min-loose", "0.2", "--json"], lab)
    assert played.returncode == 0, played.stderr
    game: Any = one_json_object(played.stdout)
    shown = one_json_object(run_jenga(["runs", "show", str(game["run_id"]), "--json"], lab).stdout)
    params = shown["params"]
    assert isinstance(params, dict) and params["choice"] == "belief"
    assert params["choice_config"] == asdict(BeliefChoiceConfig(min_loose=0.2))
    assert game["table1"]["all"]["push_tries"] <= 3
    wrong = run_jenga([*args, "--min-loose", "0.2"], lab)
    assert wrong.returncode != 0 and "--choice belief" in wrong.stderr
    notrun = run_jenga(["fit-belief", "--runs", "999", "--out", str(lab / "b.json")], lab)
    assert notrun.returncode != 0 and not (lab / "b.json").exists()
