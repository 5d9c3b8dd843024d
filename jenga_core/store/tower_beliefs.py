"""A game's belief over its tower in the store: what a row holds (:class:`TowerBeliefRow`), how a
belief is checked and packed before it is written, and the query that reads a run's back.

A belief is P(loose) of each block by index (``3 * layer + position``), NaN where nothing is
believed; it is kept as one little-endian float64 blob (:data:`~jenga_core.store.samples.F8`),
so NaN comes back as NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import and_, select
from sqlalchemy.orm import Session

from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError
from jenga_core.store.samples import F8

BLOCKS_PER_LAYER = 3
"""A tower's layers hold three blocks each: a belief has three entries a layer."""


@dataclass(frozen=True)
class TowerBeliefRow:
    """The belief of one game (its tower ``tower_id``, built from ``tower_seed``) after
    ``pushes`` of its pushes (0: before the first). ``loose`` (3 * layers,) P(loose) by block
    index, NaN where nothing is believed. ``pushed`` the (layer, position) of push number
    ``pushes`` of the game, the one the belief heard last, with its ending ``pushed_end``; None
    before the first push (or where that push is not recorded)."""

    tower_id: int
    tower_seed: int
    pushes: int
    loose: tuple[float, ...]
    pushed: tuple[int, int] | None
    pushed_end: str | None


def pack_loose(loose: np.ndarray) -> bytes:
    """``loose`` as the stored blob, after checking it: one value a block (a whole number of
    layers), each a probability or NaN. Raises :class:`StoreError` on anything else."""
    p = np.asarray(loose, dtype=F8)
    if p.ndim != 1 or not len(p) or len(p) % BLOCKS_PER_LAYER:
        raise StoreError(f"a tower belief is one P(loose) per block (3 a layer), got shape {p.shape}")
    known = p[~np.isnan(p)]
    if np.any(~np.isfinite(known)) or np.any(known < 0) or np.any(known > 1):
        raise StoreError(f"a tower belief's values are probabilities (0 to 1) or NaN, got {p}")
    return p.tobytes()


def tower_beliefs(s: Session, run_id: int) -> list[TowerBeliefRow]:
    """The tower beliefs of ``run_id``, by tower (as recorded) and then pushes, each with the
    push it heard last."""
    last_push = and_(db.Push.tower_id == db.TowerBelief.tower_id, db.Push.ordinal == db.TowerBelief.pushes - 1)
    q = (
        select(db.TowerBelief, db.Tower.seed, db.Push.layer, db.Push.position, db.Push.end)
        .join(db.Tower, db.Tower.id == db.TowerBelief.tower_id)
        .outerjoin(db.Push, last_push)
        .where(db.TowerBelief.run_id == run_id)
        .order_by(db.TowerBelief.tower_id, db.TowerBelief.pushes)
    )
    return [
        TowerBeliefRow(
            tower_id=int(row.tower_id),
            tower_seed=int(seed),
            pushes=int(row.pushes),
            loose=tuple(float(v) for v in np.frombuffer(row.loose, dtype=F8)),
            pushed=None if layer is None else (int(layer), int(position)),
            pushed_end=None if end is None else str(end),
        )
        for row, seed, layer, position, end in s.execute(q)
    ]
