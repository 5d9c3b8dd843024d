from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select

from jenga_core.bench.store import synthetic_push
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError
from jenga_core.store.store import TrialStore


def test_closing_marks_a_run_finished_failed_or_cancelled(tmp_path: Path) -> None:
    store = TrialStore.open(f"sqlite:///{tmp_path / 'j.db'}")
    ok = store.open_run(db.RunKind.TRAINING, {})
    with store.closing(ok):
        pass
    assert store.get_run(ok).status == db.RunStatus.FINISHED

    bad = store.open_run(db.RunKind.TRAINING, {})
    with pytest.raises(ZeroDivisionError), store.closing(bad):
        _ = 1 / 0
    info = store.get_run(bad)
    assert info.status == db.RunStatus.FAILED
    assert "ZeroDivisionError" in (info.error or "")

    stopped = store.open_run(db.RunKind.GAME, {})
    with pytest.raises(KeyboardInterrupt), store.closing(stopped):
        raise KeyboardInterrupt
    assert store.get_run(stopped).status == db.RunStatus.CANCELLED


def test_beliefs_of_a_push_are_written_together_or_not_at_all(tmp_path: Path) -> None:
    store = TrialStore.open(f"sqlite:///{tmp_path / 'j.db'}")
    run = store.open_run(db.RunKind.GAME, {})
    tower = store.add_tower(run, TowerSpec.sample(0))
    push = store.append_push(run, tower, 0, synthetic_push(np.random.default_rng(0), 3))
    ids = store.sample_ids(push)
    names = ("a", "b")
    with pytest.raises(StoreError, match="summing to 1"):
        store.add_beliefs(run, names, np.array([[0.5, 0.5], [0.9, 0.9], [1.0, 0.0]]), ids)
    store.add_beliefs(run, names, np.array([[0.5, 0.5], [0.1, 0.9], [1.0, 0.0]]), ids)
    with store.engine.connect() as conn:
        rows = conn.execute(select(func.count()).select_from(db.Belief)).scalar_one()
    assert rows == 3


def test_a_model_artifact_is_checked_against_its_recorded_hash(tmp_path: Path) -> None:
    store = TrialStore.open(f"sqlite:///{tmp_path / 'j.db'}")
    run = store.open_run(db.RunKind.TRAINING, {})
    model = tmp_path / "dynamics.npz"
    model.write_bytes(b"weights")
    store.add_model_artifact(run, "hma/dynamics", model, {"samples": 1})
    (artifact,) = store.model_artifacts(run)
    assert store.verify_artifact(artifact) == model
    model.write_bytes(b"weights, edited")
    with pytest.raises(StoreError, match="changed since it was recorded"):
        store.verify_artifact(artifact)
    model.unlink()
    with pytest.raises(StoreError, match="missing"):
        store.verify_artifact(artifact)
