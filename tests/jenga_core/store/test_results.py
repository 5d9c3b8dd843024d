"""What runs found, kept in the database: result documents and summary metrics, the runs table
sorted by them and filtered into parameters, runs that others use kept from deletion, and the
migration that fills the summaries of runs recorded before it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from jenga_core.bench.store import synthetic_push as make_push
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.engine import make_engine, upgrade
from jenga_core.store.errors import RunInUseError, StoreError
from jenga_core.store.store import TrialStore


@pytest.fixture
def store(tmp_path: Path) -> TrialStore:
    return TrialStore.open(f"sqlite:///{tmp_path / 'lab.db'}")


def _game_run(
    store: TrialStore, scores: list[int], params: dict[str, object] | None = None, *, close: bool = True
) -> int:
    run = store.open_run(db.RunKind.GAME, params or {})
    tower = store.add_tower(run, TowerSpec.sample(0))
    store.append_push(run, tower, 0, make_push(np.random.default_rng(len(scores)), 4))
    for score in scores:
        store.add_game(run, tower, score, "all_explored")
    if close:
        store.close_run(run, db.RunStatus.FINISHED)
    return run


def test_a_result_is_kept_with_its_summary(store: TrialStore) -> None:
    run = _game_run(store, [3, 5], close=False)
    assert store.get_run(run).result is None
    store.record_result(run, {"score_mean": 4.0, "fraction_of_max": 0.4, "score_ci95": [math.nan, 1.0], "ok": True})
    store.close_run(run, db.RunStatus.FINISHED)
    info = store.get_run(run)
    assert info.result == {"score_mean": 4.0, "fraction_of_max": 0.4, "score_ci95": [None, 1.0], "ok": True}
    assert info.summary["fraction_of_max"] == 0.4 and info.summary["games"] == 2.0
    assert info.summary["pushes"] == 1.0 and info.summary["samples"] == 4.0 and info.summary["wall_s"] >= 0
    assert "ok" not in info.summary  # booleans are not metrics
    store.record_result(run, {"score_mean": 4.0})  # written again as it goes: replaced
    assert store.get_run(run).result == {"score_mean": 4.0} and "fraction_of_max" not in store.get_run(run).summary
    assert store.summary_keys(db.RunKind.GAME) == sorted(store.get_run(run).summary)
    with pytest.raises(StoreError, match="not JSON"):
        store.record_result(run, {"what": object()})


def test_runs_sort_by_a_summary_with_the_runs_lacking_it_last(store: TrialStore) -> None:
    runs = [_game_run(store, s) for s in ([2], [9], [5])]
    bare = store.open_run(db.RunKind.EXPLORATION, {})
    by_score = store.list_runs(sort="summary.score_mean", limit=10)
    assert [r.id for r in by_score] == [runs[1], runs[2], runs[0], bare]
    assert [r.summary.get("score_mean") for r in by_score] == [9.0, 5.0, 2.0, None]
    ascending = store.list_runs(sort="summary.score_mean", descending=False, limit=2, offset=1)
    assert [r.id for r in ascending] == [runs[2], runs[1]]
    assert [r.id for r in store.list_runs(sort="id", descending=False, limit=10)] == [*runs, bare]
    assert store.count_runs() == 4 and store.count_runs(kind=db.RunKind.GAME) == 3
    with pytest.raises(StoreError, match="sort by one of"):
        store.list_runs(sort="secret")


def test_a_filter_reads_into_a_parameter(store: TrialStore) -> None:
    eight = _game_run(store, [1], {"config": {"max_pushes": 8, "noise": False, "name": "a"}})
    _game_run(store, [1], {"config": {"max_pushes": 12, "noise": True, "name": "b"}})
    assert [r.id for r in store.list_runs(params={"config.max_pushes": 8})] == [eight]
    assert [r.id for r in store.list_runs(params={"config.noise": False})] == [eight]
    assert [r.id for r in store.list_runs(params={"config.name": "a", "config.max_pushes": 8})] == [eight]
    assert store.list_runs(params={"config.max_pushes": 9}) == []
    assert store.count_runs(params={"config.max_pushes": 8}) == 1
    assert store.list_runs(params={"config.max pushes": 8}) == []
    store.log_params(eight, {"extra": {"depth": {"two": 2}}})  # parameters added later are leaves too
    assert [r.id for r in store.list_runs(params={"extra.depth.two": 2})] == [eight]


def test_a_run_that_others_use_is_kept_unless_forced(store: TrialStore) -> None:
    explore = store.open_run(db.RunKind.EXPLORATION, {})
    store.close_run(explore, db.RunStatus.FINISHED)
    train = store.open_run(db.RunKind.TRAINING, {"exploration_runs": [explore]})
    store.close_run(train, db.RunStatus.FINISHED)
    game = _game_run(store, [1], {"model_run": train})
    assert store.dependents(explore) == [train] and store.dependents(train) == [game] and store.dependents(game) == []
    with pytest.raises(RunInUseError, match=f"used by runs {game}") as caught:
        store.delete_run(train)
    assert caught.value.dependents == [game]
    store.delete_run(game)
    store.delete_run(explore, force=True)
    assert [r.id for r in store.list_runs()] == [train]


def test_the_migration_fills_the_summaries_of_runs_recorded_before_it(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'old.db'}")
    upgrade(engine, "0001")
    with engine.begin() as conn:
        conn.exec_driver_sql(
            "INSERT INTO experiments (id, name, description, created_at) VALUES (1, 'default', '', '2026-12-01')"
        )
        conn.exec_driver_sql(
            "INSERT INTO runs (id, experiment_id, kind, status, session, code_version, created_at, started_at,"
            " ended_at) VALUES (1, 1, 'game', 'finished', 'sim', 'old', '2026-12-01 10:00:00', '2026-12-01 10:00:00',"
            " '2026-12-01 10:01:30')"
        )
        conn.exec_driver_sql(
            "INSERT INTO games (run_id, consecutive_extractions, termination) VALUES (1, 4, 'x'), (1, 6, 'x')"
        )
        conn.exec_driver_sql(
            "INSERT INTO metrics (run_id, key, value, step, step_kind, time) VALUES"
            " (1, 'elbo', -50, 0, 'iteration', '2026-12-01'), (1, 'elbo', -20, 1, 'iteration', '2026-12-01')"
        )
    with engine.begin() as conn:
        conn.exec_driver_sql("INSERT INTO params (run_id, key, value) VALUES (1, 'config', '{\"max_pushes\": 8}')")
    engine.dispose()
    store = TrialStore.open(f"sqlite:///{tmp_path / 'old.db'}", recover=False)
    assert [r.id for r in store.list_runs(params={"config.max_pushes": 8})] == [1]  # its leaves were filled
    summary = store.get_run(1).summary
    assert summary == {"games": 2.0, "score_mean": 5.0, "elbo": -20.0, "wall_s": 90.0}
    assert store.get_run(1).result is None  # its document was never kept: none is made up
    store.close()
