"""A run's result document: kept as plain JSON, and the summary metrics it refreshes.

The document outlasts the lab that ran the run, so it holds only what any JSON reader takes:
:func:`plain` turns NumPy numbers, tuples, paths and enums into JSON values and refuses the
rest before anything is written.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import delete, insert
from sqlalchemy.orm import Session

from jenga_core.store import schema as db
from jenga_core.store.errors import StoreError
from jenga_core.store.summaries import document_summary, recorded_summaries


def plain(value: Any) -> Any:
    """``value`` as plain JSON: NumPy numbers as numbers, NaN and infinities as null (JSON has
    none), tuples as lists, paths and enums as strings."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, Path | enum.Enum):
        return str(value.value if isinstance(value, enum.Enum) else value)
    raise StoreError(f"a result holds {type(value).__name__} {value!r}, which is not JSON")


def refresh_summary(s: Session, run_id: int, document: Mapping[str, Any] | None) -> None:
    """Replace the run's summary metrics with what its rows give and, when it has a result
    ``document``, the numbers at the top of it."""
    summary = recorded_summaries(s.connection(), [run_id]).get(run_id, {})
    if document is not None:
        summary |= document_summary(document)
    s.execute(delete(db.RunSummary).where(db.RunSummary.run_id == run_id))
    if summary:
        s.execute(insert(db.RunSummary), [{"run_id": run_id, "key": k, "value": v} for k, v in summary.items()])
