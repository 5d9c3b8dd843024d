from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from jenga_core.bench.store import synthetic_push as make_push
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.engine import current_revision, head_revision
from jenga_core.store.errors import StoreError, UnknownRunError
from jenga_core.store.store import TrialStore


@pytest.fixture
def store(tmp_path: Path) -> TrialStore:
    return TrialStore.open(f"sqlite:///{tmp_path / 'lab.db'}")


def test_a_new_database_is_upgraded_on_first_use(store: TrialStore) -> None:
    assert current_revision(store.engine) == head_revision()
    with store.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"


def test_samples_round_trip_as_arrays_frames_and_parquet(store: TrialStore, tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    run = store.open_run(db.RunKind.EXPLORATION, {"towers": 1}, seed=4)
    tower = store.add_tower(run, TowerSpec.sample(4))
    pushes = [make_push(rng, 5), make_push(rng, 3)]
    for i, p in enumerate(pushes):
        store.append_push(run, tower, i, p)
    store.close_run(run, db.RunStatus.FINISHED)
    arrays = store.run_samples(run)
    assert len(arrays) == 8
    np.testing.assert_array_equal(arrays.state, np.vstack([p.states() for p in pushes]))
    np.testing.assert_array_equal(arrays.next_state, np.vstack([p.next_states() for p in pushes]))
    np.testing.assert_array_equal(arrays.wrist_force[5:], np.array([s.wrist_force for s in pushes[1].samples]))
    assert list(arrays.step) == [0, 1, 2, 3, 4, 0, 1, 2]
    frame = store.samples_frame(run)
    assert frame.shape[0] == 8
    assert frame["s_f_x"].tolist() == arrays.state[:, 4].tolist()
    path = store.export_parquet(run, tmp_path / "out" / "run.parquet")
    back = pd.read_parquet(path)
    pd.testing.assert_frame_equal(back, frame)


def test_runs_filter_by_kind_status_params_and_page(store: TrialStore) -> None:
    ids = []
    for i in range(7):
        kind = db.RunKind.EXPLORATION if i % 2 == 0 else db.RunKind.TRAINING
        rid = store.open_run(kind, {"towers": i % 3, "name": f"r{i}"}, seed=i)
        ids.append(rid)
        if i < 5:
            store.close_run(rid, db.RunStatus.FINISHED)
    exploration = store.list_runs(kind=db.RunKind.EXPLORATION)
    assert [r.id for r in exploration] == [ids[6], ids[4], ids[2], ids[0]]
    finished = store.list_runs(status=db.RunStatus.FINISHED, newest_first=False)
    assert [r.id for r in finished] == ids[:5]
    by_param = store.list_runs(params={"towers": 0})
    assert sorted(r.id for r in by_param) == [ids[0], ids[3], ids[6]]
    assert by_param[0].params["towers"] == 0
    page = store.list_runs(limit=2, offset=2)
    assert [r.id for r in page] == [ids[4], ids[3]]
    with pytest.raises(StoreError, match="limit"):
        store.list_runs(limit=0)


def test_a_training_set_gathers_finished_explorations(store: TrialStore) -> None:
    rng = np.random.default_rng(1)
    runs = []
    for status in (db.RunStatus.FINISHED, db.RunStatus.FINISHED, db.RunStatus.FAILED):
        rid = store.open_run(db.RunKind.EXPLORATION, {})
        tower = store.add_tower(rid, TowerSpec.sample(0))
        store.append_push(rid, tower, 0, make_push(rng, 4))
        store.close_run(rid, status)
        runs.append(rid)
    data = store.training_set()
    assert len(data) == 8
    assert set(data.run_id.tolist()) == set(runs[:2])


def test_bad_input_raises_and_writes_nothing(store: TrialStore) -> None:
    rng = np.random.default_rng(2)
    run = store.open_run(db.RunKind.EXPLORATION, {"towers": 2})
    tower = store.add_tower(run, TowerSpec.sample(0))
    good = make_push(rng, 4)
    with pytest.raises(UnknownRunError, match="no run with id 999"):
        store.append_push(999, tower, 0, good)
    wrong_shape = replace(good, samples=(replace(good.samples[0], state=np.zeros(8)), *good.samples[1:]))
    with pytest.raises(StoreError, match="state must have shape"):
        store.append_push(run, tower, 0, wrong_shape)
    force = good.samples[2].wrist_force.copy()
    force[0] = np.nan
    nan_force = replace(good, samples=(*good.samples[:2], replace(good.samples[2], wrist_force=force), good.samples[3]))
    with pytest.raises(StoreError, match="sample 2: wrist_force has a non-finite value"):
        store.append_push(run, tower, 0, nan_force)
    with pytest.raises(StoreError, match="parameter 'towers' is 2, it cannot change to 3"):
        store.log_params(run, {"towers": 3})
    store.log_params(run, {"towers": 2, "new": "ok"})
    assert store.get_run(run).params == {"towers": 2, "new": "ok"}
    assert len(store.run_samples(run)) == 0
    store.close_run(run, db.RunStatus.FINISHED)
    with pytest.raises(StoreError, match="only a running run"):
        store.append_push(run, tower, 0, good)
    with pytest.raises(StoreError, match="final status"):
        store.close_run(run, db.RunStatus.RUNNING)


def test_metrics_are_append_only_with_named_steps(store: TrialStore) -> None:
    run = store.open_run(db.RunKind.TRAINING, {})
    store.log_metric(run, "loss", 2.0, 0, db.StepKind.EPOCH)
    store.log_metric(run, "loss", 1.5, 1, db.StepKind.EPOCH)
    store.log_metric(run, "loss", 1.7, 1, db.StepKind.EPOCH)
    assert store.metrics(run, "loss") == [(0, 2.0), (1, 1.5), (1, 1.7)]
    with pytest.raises(StoreError, match="not finite"):
        store.log_metric(run, "loss", float("inf"), 2, db.StepKind.EPOCH)


def test_extractions_are_recorded(store: TrialStore) -> None:
    run = store.open_run(db.RunKind.EXPLORATION, {})
    tower = store.add_tower(run, TowerSpec.sample(0))
    push = store.append_push(run, tower, 0, make_push(np.random.default_rng(3)))
    rec = ExtractionRecord(2, 1, ExtractionEnd.PLACED, (18, 0), 0.0002, 0.0004)
    assert store.append_extraction(run, tower, push, rec) > 0


def test_models_games_and_beliefs_are_recorded(store: TrialStore, tmp_path: Path) -> None:
    run = store.open_run(db.RunKind.TRAINING, {})
    weights = tmp_path / "bnn.npz"
    weights.write_bytes(b"weights")
    store.add_model_artifact(run, "bnn", weights, {"runs": [1, 2], "samples": 90})
    (artifact,) = store.model_artifacts(run)
    assert artifact.sha256 == hashlib.sha256(b"weights").hexdigest()
    assert artifact.trained_on == {"runs": [1, 2], "samples": 90}
    with pytest.raises(StoreError, match="not a file"):
        store.add_model_artifact(run, "bnn", tmp_path / "missing.npz", {})
    assert store.add_game(run, None, 12, "tower_toppled") > 0
    with pytest.raises(StoreError, match="negative"):
        store.add_game(run, None, -1, None)
    store.add_belief(run, ["no block", "no move", "easy", "hard"], np.array([0.1, 0.2, 0.3, 0.4]))
    with pytest.raises(StoreError, match="summing to 1"):
        store.add_belief(run, ["a", "b"], np.array([0.5, 0.6]))


def test_two_writers_at_once_never_see_a_locked_database(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lab.db'}"
    stores = [TrialStore.open(url), TrialStore.open(url)]
    runs = [s.open_run(db.RunKind.EXPLORATION, {"writer": i}) for i, s in enumerate(stores)]
    towers = [s.add_tower(r, TowerSpec.sample(0)) for s, r in zip(stores, runs, strict=True)]
    errors: list[BaseException] = []

    def write(i: int) -> None:
        rng = np.random.default_rng(i)
        try:
            for k in range(40):
                stores[i].append_push(runs[i], towers[i], k, make_push(rng, 45))
        except BaseException as exc:  # collected and re-raised below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors
    assert [len(stores[0].run_samples(r)) for r in runs] == [40 * 45, 40 * 45]


CHILD = textwrap.dedent(
    """
    import sys, numpy as np
    from jenga_core.store.store import TrialStore
    from jenga_core.store import schema as db
    from jenga_core.sim.blocks import TowerSpec
    from jenga_core.bench.store import synthetic_push as make_push
    store = TrialStore.open(sys.argv[1])
    run = store.open_run(db.RunKind.EXPLORATION, {"child": True})
    tower = store.add_tower(run, TowerSpec.sample(0))
    rng = np.random.default_rng(0)
    i = 0
    while True:
        store.append_push(run, tower, i, make_push(rng, 45))
        i += 1
        print(i, flush=True)
    """
)


def test_sigkill_mid_exploration_loses_at_most_the_push_in_flight(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lab.db'}"
    TrialStore.open(url).close()
    root = Path(__file__).resolve().parents[3]
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, url],
        stdout=subprocess.PIPE,
        text=True,
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
    )
    assert proc.stdout is not None
    committed = 0
    for line in proc.stdout:  # bounded: the child is killed after 30 committed pushes
        committed = int(line)
        if committed >= 30:
            break
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    # the child may have reported more pushes before the kill landed (a loaded machine)
    committed = max([committed, *(int(line) for line in proc.stdout.read().split())])
    store = TrialStore.open(url)
    (run,) = store.list_runs()
    assert run.status == db.RunStatus.INTERRUPTED
    samples = store.run_samples(run.id)
    # Every push the child reported committed is there, whole; at most one more got in.
    assert committed * 45 <= len(samples) <= (committed + 1) * 45
    assert len(samples) % 45 == 0
    expected = make_push(np.random.default_rng(0), 45)
    np.testing.assert_array_equal(samples.state[:45], expected.states())
