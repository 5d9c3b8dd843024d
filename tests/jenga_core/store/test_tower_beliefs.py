"""A game's belief over its tower in the trial database: written with its tower and pushes so far
by the game recorder, read back with NaN intact and the push each belief heard last, refused
when malformed, deleted with its run, and its table made by a migration over an older database."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import func, inspect, select

from jenga_core.bench.store import synthetic_push as make_push
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.engine import make_engine, upgrade
from jenga_core.store.errors import StoreError
from jenga_core.store.recording import GameRecorder
from jenga_core.store.store import TrialStore

LAYERS = 18
CONCEPTS = ("no block", "no move", "easy move", "hard move")


@pytest.fixture
def store(tmp_path: Path) -> TrialStore:
    return TrialStore.open(f"sqlite:///{tmp_path / 'lab.db'}")


def _belief(seed: int, playable: int = LAYERS - 3) -> np.ndarray:
    """P(loose) of the playable layers' blocks, NaN above them."""
    loose = np.full(3 * LAYERS, np.nan)
    loose[: 3 * playable] = np.random.default_rng(seed).uniform(size=3 * playable)
    return loose


def _same(got: tuple[float, ...], want: np.ndarray) -> bool:
    return len(got) == len(want) and all(
        (math.isnan(g) and math.isnan(w)) or g == w for g, w in zip(got, want, strict=True)
    )


def test_the_recorder_keeps_each_belief_with_its_tower_and_pushes(store: TrialStore) -> None:
    run = store.open_run(db.RunKind.GAME, {"choice": "belief"})
    recorder = GameRecorder(store, run, CONCEPTS)
    rng = np.random.default_rng(0)
    written: list[tuple[int, np.ndarray]] = []
    for seed in (1000, 1001):
        recorder.game_started(TowerSpec.sample(seed))
        written.append((seed, _belief(10 * seed)))
        recorder.believed(written[-1][1])
        for k, layer in enumerate((2, 7)):
            recorder.pushed(make_push(rng, 3, layer=layer), None)
            written.append((seed, _belief(10 * seed + k + 1)))
            recorder.believed(written[-1][1])
    store.close_run(run, db.RunStatus.FINISHED)

    rows = store.tower_beliefs(run)
    assert [(r.tower_seed, r.pushes) for r in rows] == [(s, k) for s in (1000, 1001) for k in range(3)]
    assert rows[0].tower_id == rows[2].tower_id != rows[3].tower_id
    for row, (_, loose) in zip(rows, written, strict=True):
        assert _same(row.loose, loose), "the values, NaN included, come back as written"
    assert math.isnan(rows[0].loose[-1]) and not math.isnan(rows[0].loose[0])
    # each belief names the push it heard last: none before the first
    assert [(r.pushed, r.pushed_end) for r in rows[:3]] == [
        (None, None),
        ((2, 1), "max_distance"),
        ((7, 1), "max_distance"),
    ]


def test_a_run_without_tower_beliefs_reads_none(store: TrialStore) -> None:
    run = store.open_run(db.RunKind.GAME, {})
    store.add_tower(run, TowerSpec.sample(0))
    assert store.tower_beliefs(run) == []
    with pytest.raises(StoreError, match="no run with id 999"):
        store.tower_beliefs(999)


@pytest.mark.parametrize(
    ("loose", "why"),
    [
        (np.full(3 * LAYERS, 1.5), "probabilities"),
        (np.full(3 * LAYERS, -0.1), "probabilities"),
        (np.full(3 * LAYERS, np.inf), "probabilities"),
        (np.full(3 * LAYERS + 1, 0.5), "3 a layer"),
        (np.full((LAYERS, 3), 0.5), "3 a layer"),
        (np.array([]), "3 a layer"),
    ],
)
def test_a_malformed_belief_is_refused_and_nothing_is_written(store: TrialStore, loose: np.ndarray, why: str) -> None:
    run = store.open_run(db.RunKind.GAME, {})
    tower = store.add_tower(run, TowerSpec.sample(0))
    with pytest.raises(StoreError, match=why):
        store.add_tower_belief(run, tower, 0, loose)
    assert store.tower_beliefs(run) == []


def test_a_belief_goes_once_to_a_tower_of_its_own_running_run(store: TrialStore) -> None:
    run = store.open_run(db.RunKind.GAME, {})
    tower = store.add_tower(run, TowerSpec.sample(0))
    other = store.open_run(db.RunKind.GAME, {})
    loose = _belief(0)
    with pytest.raises(StoreError, match="cannot be negative"):
        store.add_tower_belief(run, tower, -1, loose)
    with pytest.raises(StoreError, match=f"run {other} has no tower {tower}"):
        store.add_tower_belief(other, tower, 0, loose)
    store.add_tower_belief(run, tower, 0, loose)
    with pytest.raises(StoreError, match="already has its belief after 0 pushes"):
        store.add_tower_belief(run, tower, 0, _belief(1))
    store.close_run(run, db.RunStatus.FINISHED)
    with pytest.raises(StoreError, match="only a running run"):
        store.add_tower_belief(run, tower, 1, loose)
    ((row,),) = [store.tower_beliefs(run)]
    assert _same(row.loose, loose)


def test_deleting_a_run_deletes_its_tower_beliefs_only(store: TrialStore) -> None:
    kept, gone = (store.open_run(db.RunKind.GAME, {}) for _ in range(2))
    for run in (kept, gone):
        tower = store.add_tower(run, TowerSpec.sample(run))
        for k in range(3):
            store.add_tower_belief(run, tower, k, _belief(k))
        store.close_run(run, db.RunStatus.FINISHED)
    store.delete_run(gone)
    with store.engine.connect() as conn:
        left = conn.execute(select(func.count()).select_from(db.TowerBelief).where(db.TowerBelief.run_id == gone))
        assert left.scalar_one() == 0
    assert [r.pushes for r in store.tower_beliefs(kept)] == [0, 1, 2]


def test_the_migration_adds_the_table_to_an_older_database(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'old.db'}"
    engine = make_engine(url)
    upgrade(engine, "0003")
    assert not inspect(engine).has_table("tower_beliefs")
    engine.dispose()
    store = TrialStore.open(url, recover=False)  # upgraded on first use
    assert inspect(store.engine).has_table("tower_beliefs")
    with store.engine.connect() as conn:  # the migrations build the schema the models describe
        assert compare_metadata(MigrationContext.configure(conn), db.Base.metadata) == []
    run = store.open_run(db.RunKind.GAME, {})
    tower = store.add_tower(run, TowerSpec.sample(0))
    store.add_tower_belief(run, tower, 0, _belief(0))
    assert [r.pushes for r in store.tower_beliefs(run)] == [0]
    store.close()
