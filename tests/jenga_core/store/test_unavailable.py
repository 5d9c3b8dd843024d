"""A database that refuses writes (its disk full, or read-only): a clear StoreUnavailable, the
failed write leaves nothing, what was committed reads back, the file stays intact, and writes
go on once the disk has room again. The REST API answers 503 with the same message."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from jenga_core.bench.store import synthetic_push
from jenga_core.sim.tower import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreUnavailable
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.settings import Settings


@contextmanager
def _refusing(store: TrialStore, pragma: str) -> Iterator[None]:
    """Every connection of the store runs ``pragma`` (e.g. no room for one more page)."""

    def apply(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.execute(pragma)

    event.listen(store.engine, "connect", apply)
    store.engine.dispose()  # new connections from now on
    try:
        yield
    finally:
        event.remove(store.engine, "connect", apply)
        store.engine.dispose()


def _full(store: TrialStore, path: Path) -> str:
    with sqlite3.connect(path) as con:
        pages = con.execute("PRAGMA page_count").fetchone()[0]
    return f"PRAGMA max_page_count = {pages}"  # the file may not grow: a full disk


@pytest.mark.parametrize("refusal", ["disk full", "read-only"])
def test_a_refused_write_is_clear_loses_nothing_committed_and_corrupts_nothing(tmp_path: Path, refusal: str) -> None:
    path = tmp_path / "jenga.db"
    store = TrialStore.open(f"sqlite:///{path}")
    run = store.open_run(db.RunKind.EXPLORATION, {"towers": 1}, seed=0)
    tower = store.add_tower(run, TowerSpec.sample(0))
    rng = np.random.default_rng(0)
    store.append_push(run, tower, 0, synthetic_push(rng, 10))
    pragma = _full(store, path) if refusal == "disk full" else "PRAGMA query_only = ON"
    with _refusing(store, pragma):
        with pytest.raises(StoreUnavailable, match=r"cannot be written .*free disk space or make it writable"):
            for k in range(1, 400):  # a full disk refuses once the file's free pages are used
                store.append_push(run, tower, k, synthetic_push(rng, 50))
        kept = store.count_samples(run)
        if refusal == "read-only":  # (a full disk may still fit a small row in a page it has)
            with pytest.raises(StoreUnavailable):
                store.open_run(db.RunKind.TRAINING, {}, seed=0)
        with pytest.raises(StoreUnavailable), store.closing(run):  # closing cannot close it: the run's own error wins
            store.append_push(run, tower, 999, synthetic_push(rng, 50))
        assert store.count_samples(run) == kept >= 10  # reads go on; nothing half-written
    with sqlite3.connect(path) as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    # closed as failed if that small write still fitted, else left running (interrupted on reopen)
    assert store.get_run(run).status in (db.RunStatus.FAILED, db.RunStatus.RUNNING)
    again = store.open_run(db.RunKind.EXPLORATION, {"towers": 1}, seed=1)  # room again: writes go on
    store.append_push(again, store.add_tower(again, TowerSpec.sample(1)), 0, synthetic_push(rng, 5))
    assert store.count_samples(again) == 5 and store.count_samples(run) == kept
    store.close()


def test_the_api_answers_503_when_the_database_refuses_writes(tmp_path: Path) -> None:
    with TestClient(create_app(Settings(data_dir=tmp_path, viewers=False))) as client:
        store: TrialStore = client.app.state.store  # type: ignore[attr-defined]
        with _refusing(store, "PRAGMA query_only = ON"):
            r = client.post("/api/v1/jobs/evaluations", json={"preset": "ci", "workers": 1})
            assert r.status_code == 503 and "cannot be written" in r.json()["detail"]
            assert client.get("/api/v1/runs").status_code == 200  # reading still works
