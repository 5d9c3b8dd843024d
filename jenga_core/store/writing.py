"""The store's write path: one writer at a time, and the push hot path through the driver.

Every write of a :class:`~jenga_core.store.store.TrialStore` holds one :class:`WriteLock`, so
concurrent writers in a process queue instead of meeting SQLite's busy error, and a write the
database refuses comes out as :class:`~jenga_core.store.errors.StoreUnavailable`. A push and
its samples go through pre-compiled statements on a plain DB-API cursor
(:class:`PushWriter`): SQLAlchemy's per-row parameter processing costs more than SQLite's
insert there.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import Engine, bindparam, insert, select

from jenga_core.primitives.records import PushRecord
from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError, StoreUnavailable, UnknownRunError, refuses_writes


class WriteLock:
    """One writer at a time; a write the database refuses (disk full, read-only) comes out as
    :class:`StoreUnavailable` with what to do, instead of the driver's error."""

    def __init__(self) -> None:
        self._lock = threading.Lock()

    def __enter__(self) -> None:
        self._lock.acquire()

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: object) -> None:
        self._lock.release()
        if exc is not None and refuses_writes(exc):
            reason = str(getattr(exc, "orig", exc))
            raise StoreUnavailable(
                f"the trial database cannot be written ({reason}): free disk space or make it writable;"
                " nothing of this write was kept, everything before it is"
            ) from exc


@contextmanager
def driver_transaction(engine: Engine) -> Iterator[Any]:
    """A DB-API cursor in one transaction on a pooled connection: commit or roll back."""
    raw = engine.raw_connection()
    try:
        cur = raw.cursor()
        try:
            yield cur
            raw.commit()
        except BaseException:
            raw.rollback()
            raise
        finally:
            cur.close()
    finally:
        raw.close()


class PushWriter:
    """A push row and its sample rows written through the driver with statements compiled
    once for ``engine``'s dialect."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._sample_cols = ["run_id", "push_id", "step", "time", "data"]
        self._push_cols = [c.name for c in db.Push.__table__.c if c.name != "id"]
        self._sample_insert = self._compile(insert(db.Sample), self._sample_cols)
        push_insert = insert(db.Push).returning(db.Push.id)
        self._push_insert = self._compile(push_insert, self._push_cols)
        self._status_select = str(
            select(db.Run.__table__.c.status)
            .where(db.Run.__table__.c.id == bindparam("id"))
            .compile(dialect=engine.dialect)
        )
        self._processors: dict[str, Any] = {}
        for c in self._push_cols:
            self._processors[c] = db.Push.__table__.c[c].type.bind_processor(engine.dialect)
        self._positional = engine.dialect.paramstyle in ("qmark", "format", "numeric")

    def write(self, push_row: dict[str, Any], record: PushRecord, blobs: list[bytes]) -> int:
        """Insert ``push_row`` (every push column but the id) and one sample row per blob in
        one transaction, if its run is running; returns the push's id."""
        run_id = push_row["run_id"]
        with driver_transaction(self.engine) as cur:
            cur.execute(self._status_select, (run_id,) if self._positional else {"id": run_id})
            found = cur.fetchone()
            if found is None:
                raise UnknownRunError(f"no run with id {run_id}")
            if found[0] != db.RunStatus.RUNNING.value:
                raise StoreError(f"run {run_id} is {found[0]}; only a running run takes new records")
            cur.execute(self._push_insert, self._bind(push_row, self._push_cols))
            push_id = int(cur.fetchone()[0])
            if blobs:
                # Plain ints, floats and bytes need no type processing on any driver.
                rows: list[Any] = [
                    (run_id, push_id, int(x.step), float(x.time), blob)
                    for x, blob in zip(record.samples, blobs, strict=True)
                ]
                if not self._positional:
                    rows = [dict(zip(self._sample_cols, r, strict=True)) for r in rows]
                cur.executemany(self._sample_insert, rows)
            return push_id

    def _compile(self, stmt: Any, cols: list[str]) -> str:
        values: dict[str, Any] = {c: bindparam(c) for c in cols}
        return str(stmt.values(values).compile(dialect=self.engine.dialect))

    def _bind(self, row: dict[str, Any], cols: list[str]) -> Any:
        """Driver parameters for a row: each value through its column type's bind processor,
        as a tuple in column order for positional parameter styles."""
        values = {c: (row[c] if self._processors[c] is None else self._processors[c](row[c])) for c in cols}
        return tuple(values[c] for c in cols) if self._positional else values
