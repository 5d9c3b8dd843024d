"""``jenga bench store``: insert throughput, read-back time and run-list query latency."""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy import insert
from sqlalchemy.orm import Session

from jenga_core.primitives.records import PushEnd, PushRecord, Sample
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore

SAMPLES_PER_PUSH = 45


@dataclass(frozen=True)
class StoreBench:
    """``insert_samples_per_second``: samples written through ``append_push`` (one
    transaction per 45-sample push); ``read_seconds``: reading ``read_samples`` back as arrays;
    ``list_ms_median`` / ``list_ms_p95``: a filtered (kind, status, parameter), paged run list
    over ``runs`` runs."""

    database: str
    samples: int
    insert_seconds: float
    insert_samples_per_second: float
    read_samples: int
    read_seconds: float
    runs: int
    list_queries: int
    list_ms_median: float
    list_ms_p95: float


def synthetic_push(rng: np.random.Generator, n: int = SAMPLES_PER_PUSH, layer: int = 0) -> PushRecord:
    """A push record of ``n`` samples of random numbers, for benchmarks and tests of storage."""
    samples = tuple(
        Sample(
            step=k,
            state=rng.normal(size=9),
            action=rng.normal(size=3),
            next_state=rng.normal(size=9),
            block_pose=rng.normal(size=4),
            finger_position=rng.normal(size=3),
            wrist_force=rng.normal(size=3),
            time=0.012 * k,
        )
        for k in range(n)
    )
    return PushRecord(layer, 1, PushEnd.MAX_DISTANCE, samples, 0.03, 0.2, 0.0001)


def bench_store(
    samples: int = 100_000, runs: int = 10_000, queries: int = 50, folder: Path | None = None
) -> StoreBench:
    """Measure on a fresh SQLite file in ``folder`` (a temporary folder by default)."""
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        store = TrialStore.open(url)
        rng = np.random.default_rng(0)
        run_id = store.open_run(db.RunKind.EXPLORATION, {"bench": True}, seed=0)
        tower_id = store.add_tower(run_id, TowerSpec.sample(0))
        insert_s = 0.0
        written = 0
        for i in range(-(-samples // SAMPLES_PER_PUSH)):
            record = synthetic_push(rng)  # made as exploration makes them, one at a time
            t0 = time.perf_counter()
            store.append_push(run_id, tower_id, i, record)
            insert_s += time.perf_counter() - t0
            written += len(record.samples)
        store.close_run(run_id, db.RunStatus.FINISHED)

        t0 = time.perf_counter()
        arrays = store.run_samples(run_id)
        read_s = time.perf_counter() - t0

        fill_runs(store, runs)
        kinds = list(db.RunKind)
        latencies = []
        for q in range(queries):
            t0 = time.perf_counter()
            store.list_runs(
                kind=kinds[q % len(kinds)],
                status=db.RunStatus.FINISHED,
                params={"towers": 1 + q % 5},
                limit=20,
                offset=20 * (q % 4),
            )
            latencies.append((time.perf_counter() - t0) * 1e3)
        store.close()
    return StoreBench(
        database="sqlite (WAL, synchronous=NORMAL)",
        samples=written,
        insert_seconds=insert_s,
        insert_samples_per_second=written / insert_s,
        read_samples=len(arrays),
        read_seconds=read_s,
        runs=runs + 1,
        list_queries=queries,
        list_ms_median=statistics.median(latencies),
        list_ms_p95=float(np.percentile(latencies, 95)),
    )


def fill_runs(store: TrialStore, n: int) -> None:
    """Bulk-create ``n`` runs with four parameters each (one a nested ``config``) and two summary
    metrics (``score_mean``, ``samples``): set-up, not measured."""
    kinds, statuses = list(db.RunKind), list(db.RunStatus)
    now = db.utcnow()
    with Session(store.engine) as s, s.begin():
        exp = db.Experiment(name="bench")
        s.add(exp)
        s.flush()
        first = (s.query(db.Run.id).order_by(db.Run.id.desc()).limit(1).scalar() or 0) + 1
        s.execute(
            insert(db.Run),
            [
                {
                    "id": first + i,
                    "experiment_id": exp.id,
                    "kind": kinds[i % len(kinds)],
                    "status": statuses[i % len(statuses)],
                    "session": db.SessionKind.SIM,
                    "seed": i,
                    "code_version": "bench",
                    "created_at": now,
                }
                for i in range(n)
            ],
        )
        s.execute(
            insert(db.Param),
            [
                {"run_id": first + i, "key": key, "value": value}
                for i in range(n)
                for key, value in (
                    ("towers", str(1 + i % 5)),
                    ("seed", str(i)),
                    ("command", '"explore"'),
                    ("config", json.dumps({"max_pushes": 4 + i % 8, "inference": "window"})),
                )
            ],
        )
        s.execute(
            insert(db.ParamLeaf),
            [{"run_id": first + i, "path": "config.max_pushes", "value": str(4 + i % 8)} for i in range(n)]
            + [{"run_id": first + i, "path": "config.inference", "value": '"window"'} for i in range(n)],
        )
        s.execute(
            insert(db.RunSummary),
            [
                {"run_id": first + i, "key": key, "value": value}
                for i in range(n)
                for key, value in (("score_mean", float((7 * i) % 23)), ("samples", float(100 + i)))
            ],
        )
