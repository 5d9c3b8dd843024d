"""What the store raises: bad input (:class:`StoreError`) and its kinds, and a database that
refuses writes (:class:`StoreUnavailable`).

Every error is a :class:`StoreError`, so a caller that only needs "the store said no" catches
one class; :class:`StoreUnavailable` is a :class:`~jenga_core.files.DiskUnavailable` first, so
the app answers it as the disk's refusal (503), not as bad input.
"""

from __future__ import annotations

import sqlite3

from sqlalchemy.exc import OperationalError

from jenga_core.files import DiskUnavailable

SHOWN_DEPENDENTS = 20
"""Most dependent runs a :class:`RunInUseError` names (the rest are "..."), a count."""


class StoreError(ValueError):
    """Bad input to the store: nothing was written."""


class StoreUnavailable(DiskUnavailable, StoreError):  # noqa: N818 - reads as the state of the store
    """The database refuses writes (its disk is full, or it is read-only): the write that met
    it left nothing behind (its transaction rolled back); what was committed before stands."""


class UnknownRunError(StoreError, LookupError):
    pass


class RunInUseError(StoreError):
    """A run that other runs depend on was asked to be deleted without ``force``."""

    def __init__(self, run_id: int, dependents: list[int]) -> None:
        more = " ..." if len(dependents) > SHOWN_DEPENDENTS else ""
        shown = ", ".join(str(d) for d in dependents[:SHOWN_DEPENDENTS]) + more
        super().__init__(f"run {run_id} is used by runs {shown}: delete with force to delete it anyway")
        self.run_id = run_id
        self.dependents = dependents


_UNAVAILABLE = ("database or disk is full", "disk is full", "no space left", "readonly", "read-only", "disk i/o error")


def refuses_writes(exc: BaseException) -> bool:
    """Whether ``exc`` is the driver saying the database cannot be written (disk full,
    read-only, I/O error), as opposed to a bad statement or a busy database."""
    text = str(exc).lower()
    return isinstance(exc, OperationalError | sqlite3.OperationalError) and any(m in text for m in _UNAVAILABLE)
