"""``jenga train`` end to end (explore -> train -> play -> table1, all recorded) and
``jenga train-segnet``."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from jenga_core.experiments.train import CONCEPTS_FIGURE
from jenga_core.game.tower_belief import LayerPatterns
from jenga_core.perception.segnet import load_segnet
from jenga_core.perception.synthetic import SyntheticConfig
from jenga_core.perception.train_segnet import TrainConfig
from server.cli import main
from server.cli.train import SEGNET_DEFAULTS
from tests.server.test_cli import one_json_object, run_jenga


@pytest.fixture
def _one_torch_thread() -> Iterator[None]:
    """``train-segnet`` sets torch's thread count (to 1): put back what the process had."""
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_train_records_a_training_run_with_its_model_files(lab: Path, tmp_path: Path) -> None:
    proc = run_jenga(["train", "--iterations", "300", "--out", str(tmp_path / "copy"), "--json"], lab)
    assert proc.returncode == 0, proc.stderr
    doc = one_json_object(proc.stdout)
    run_id = doc["run_id"]
    model = Path(str(doc["model"]))
    files = {"concepts.json", "dynamics.npz", "manifest.json", "tower_belief.json"}
    assert {p.name for p in model.iterdir()} == files | {CONCEPTS_FIGURE}
    assert {p.name for p in (tmp_path / "copy").iterdir()} == files, "the copy chooses by its belief too"
    assert LayerPatterns.load(model / "tower_belief.json").pushes_seen > 0
    counts = doc["concept_counts"]
    assert isinstance(counts, dict) and sum(counts.values()) == doc["samples"]
    shown = one_json_object(run_jenga(["runs", "show", str(run_id), "--json"], lab).stdout)
    assert shown["kind"] == "training" and shown["status"] == "finished"

    played = run_jenga(
        [
            *("play", "--model", str(run_id), "--towers", "1", "--max-pushes", "2"),
            *("--no-expected-max", "--inference", "hmm", "--choice", "belief", "--json"),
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


@pytest.mark.usefixtures("_one_torch_thread")
def test_train_segnet_records_the_data_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "net.npz"
    argv = ["train-segnet", "--frames", "2", "--epochs", "1", "--validation", "0", "--out", str(out), "--json"]
    assert main([*argv, "--plain-share", "0.5", "--plain-disturbed", "--min-pushed", "1", "--shadow-share", "0.5"]) == 0
    _, meta = load_segnet(out)
    training = meta["training"]
    assert training["command"].startswith("jenga train-segnet --seed 0 --frames 2 --epochs 1 --validation 0")
    assert "--plain-disturbed" in training["command"] and "--min-pushed 1" in training["command"]
    assert training["config"]["plain_share"] == 0.5 and training["config"]["plain_disturbed"] is True
    assert training["synthetic"]["min_pushed"] == 1 and training["synthetic"]["shadow_share"] == 0.5
    doc = one_json_object(capsys.readouterr().out)
    assert doc["file"] == str(out) and doc["command"] == training["command"]


def test_train_segnet_defaults_are_the_configs() -> None:
    config, synthetic = TrainConfig(), SyntheticConfig()
    expected = {f: getattr(config, f) for f in ("frames", "epochs", "plain_share")}
    expected |= {f: getattr(synthetic, f) for f in ("min_pushed", "max_pushed", "push_range", "shadow_share")}
    assert expected == SEGNET_DEFAULTS
