"""A push's samples in the database and back: the blob each sample is stored as, and the
samples read back as arrays, a pandas frame or a Parquet file.

A sample's vectors are stored as one little-endian float64 blob in :data:`SAMPLE_VECTORS`
order, so a run's samples read back with one query and one :func:`numpy.frombuffer` instead
of a row of columns each.
"""

from __future__ import annotations

import gc
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from sqlalchemy import Engine, literal_column, select

from jenga_core.primitives.records import ACTION_DIM, ACTION_FIELDS, STATE_DIM, STATE_FIELDS, PushRecord
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError
from jenga_core.store.writing import driver_transaction

F8 = np.dtype("<f8")
"""The stored float: little-endian float64, for sample blobs and belief probabilities."""
SAMPLE_VECTORS: dict[str, int] = {
    "state": STATE_DIM,
    "action": ACTION_DIM,
    "next_state": STATE_DIM,
    "block_pose": 4,
    "finger_position": 3,
    "wrist_force": 3,
}
"""Each stored sample vector and its length, in the order they lie in a sample's blob."""
SAMPLE_WIDTH = sum(SAMPLE_VECTORS.values())


@dataclass(frozen=True)
class SampleArrays:
    """Samples as arrays, one row per sample: ``state`` (n, 9), ``action`` (n, 3),
    ``next_state`` (n, 9), ``block_pose`` (n, 4), ``finger_position`` (n, 3), ``wrist_force``
    (n, 3), and ``run_id``, ``push_id``, ``step``, ``time`` (n,)."""

    run_id: np.ndarray
    push_id: np.ndarray
    step: np.ndarray
    time: np.ndarray
    state: np.ndarray
    action: np.ndarray
    next_state: np.ndarray
    block_pose: np.ndarray
    finger_position: np.ndarray
    wrist_force: np.ndarray

    def __len__(self) -> int:
        return len(self.step)


def pack_samples(record: PushRecord) -> list[bytes]:
    """Validate every sample's vectors; one float64 blob per sample (``SAMPLE_VECTORS`` order)."""
    n = len(record.samples)
    if n == 0:
        return []
    blocks = []
    for name, width in SAMPLE_VECTORS.items():
        try:
            block = np.asarray([getattr(x, name) for x in record.samples], dtype=F8)
        except ValueError:
            block = np.zeros((0, 0))
        if block.shape != (n, width):
            k, shape = next(
                (k, np.shape(getattr(x, name)))
                for k, x in enumerate(record.samples)
                if np.shape(getattr(x, name)) != (width,)
            )
            raise StoreError(f"sample {k}: {name} must have shape ({width},), got {shape}")
        if not np.isfinite(block).all():
            k = int(np.flatnonzero(~np.isfinite(block).all(axis=1))[0])
            raise StoreError(f"sample {k}: {name} has a non-finite value: {block[k].tolist()}")
        blocks.append(block)
    raw = np.hstack(blocks).tobytes()
    size = SAMPLE_WIDTH * F8.itemsize
    return [raw[i * size : (i + 1) * size] for i in range(n)]


def read_samples(engine: Engine, run_ids: Sequence[int], offset: int, limit: int | None) -> SampleArrays:
    """The samples of ``run_ids`` in write order (run, push, step), ``offset`` and ``limit``
    paging through them; the runs are known to exist."""
    stmt = (
        select(db.Sample.run_id, db.Sample.push_id, db.Sample.step, db.Sample.time, db.Sample.data)
        .where(db.Sample.run_id.in_(list(run_ids)))
        .order_by(db.Sample.run_id, db.Sample.push_id, db.Sample.step)
    )
    if limit is not None or offset:
        # literal LIMIT and OFFSET: the statement is compiled with literal binds below
        stmt = stmt.limit(literal_column(str(limit if limit is not None else 2**62))).offset(
            literal_column(str(offset))
        )
    # Plain DB-API rows: SQLAlchemy's row processing would cost more than the query here.
    sql = str(stmt.compile(dialect=engine.dialect, compile_kwargs={"literal_binds": True}))
    gc_was_on = gc.isenabled()
    gc.disable()  # 100,000 rows make 500,000 objects, none in a cycle: no need to scan them
    try:
        with driver_transaction(engine) as cur:
            cur.execute(sql)
            rows = cur.fetchall()
    finally:
        if gc_was_on:
            gc.enable()
    run_col, push_col, step_col, time_col, data_col = zip(*rows, strict=True) if rows else ((),) * 5
    flat = np.frombuffer(b"".join(data_col), dtype=F8).reshape(len(rows), SAMPLE_WIDTH)
    vectors, start = {}, 0
    for name, width in SAMPLE_VECTORS.items():
        vectors[name] = flat[:, start : start + width]
        start += width
    return SampleArrays(
        run_id=np.asarray(run_col, dtype=np.int64),
        push_id=np.asarray(push_col, dtype=np.int64),
        step=np.asarray(step_col, dtype=np.int64),
        time=np.asarray(time_col, dtype=float),
        **vectors,
    )


def samples_frame(arr: SampleArrays) -> pd.DataFrame:
    """``arr`` as a pandas DataFrame with one named column per vector component
    (``s_q_x`` .. ``s_J_y``, ``a_phi`` .., ``s1_q_x`` .., ``block_x`` ..)."""
    data: dict[str, np.ndarray] = {"run_id": arr.run_id, "push_id": arr.push_id, "step": arr.step, "time": arr.time}
    names = {
        "state": [f"s_{f}" for f in STATE_FIELDS],
        "action": [f"a_{f}" for f in ACTION_FIELDS],
        "next_state": [f"s1_{f}" for f in STATE_FIELDS],
        "block_pose": ["block_x", "block_y", "block_z", "block_theta"],
        "finger_position": ["finger_x", "finger_y", "finger_z"],
        "wrist_force": ["wrist_fx", "wrist_fy", "wrist_fz"],
    }
    for vec, cols in names.items():
        values = getattr(arr, vec)
        for j, col in enumerate(cols):
            data[col] = values[:, j]
    return pd.DataFrame(data)


def write_parquet(frame: pd.DataFrame, path: Path) -> Path:
    """Write ``frame`` to a Parquet file at ``path`` through a temporary file beside it, so a
    reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    frame.to_parquet(tmp, index=False)
    tmp.replace(path)
    return path
