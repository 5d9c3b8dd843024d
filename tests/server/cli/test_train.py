"""``jenga train`` end to end: explore -> train -> play -> table1, all recorded."""

from __future__ import annotations

from pathlib import Path

from jenga_core.experiments.train import CONCEPTS_FIGURE
from tests.server.test_cli import one_json_object, run_jenga


def test_train_records_a_training_run_with_its_model_files(lab: Path) -> None:
    proc = run_jenga(["train", "--iterations", "300", "--json"], lab)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    run_id = doc["run_id"]
    model = Path(str(doc["model"]))
    assert {p.name for p in model.iterdir()} == {"concepts.json", "dynamics.npz", "manifest.json", CONCEPTS_FIGURE}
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
