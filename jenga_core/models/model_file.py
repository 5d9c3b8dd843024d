"""One file per fitted model or policy: an ``.npz`` of arrays with a JSON ``metadata`` entry
(format version, kind, the state and action field names, and what the model adds). Never
pickled: files are read with ``allow_pickle=False``. Every model of the lab (the BNN, the
baselines, the PPO policy, the segmentation net) writes and reads through these two functions."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jenga_core.files import atomic_path
from jenga_core.primitives.records import ACTION_FIELDS, STATE_FIELDS


def write_model_file(
    path: Path,
    kind: str,
    version: int,
    meta: Mapping[str, Any],
    arrays: Mapping[str, np.ndarray],
    *,
    kind_key: str = "model_kind",
    fields: bool = True,
) -> None:
    """Write ``arrays`` and a metadata entry: ``meta`` with the format ``version``, the
    ``kind`` (under ``kind_key``) and, with ``fields``, the state and action field names (a
    file that is not a dynamics model or policy, e.g. segmentation weights, leaves them out)."""
    header = {"format_version": version, kind_key: kind, **meta}
    if fields:
        header |= {"state_fields": list(STATE_FIELDS), "action_fields": list(ACTION_FIELDS)}
    entries = {**arrays, "metadata": np.array(json.dumps(header))}
    savez: Callable[..., None] = np.savez
    with atomic_path(Path(path)) as tmp, tmp.open("wb") as fh:
        savez(fh, **entries)


def read_model_file(
    path: Path, kind: str, version: int, name: str, *, kind_key: str = "model_kind", fields: bool = True
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and arrays of a file written by :func:`write_model_file`. Raises
    ValueError, naming ``name`` (the reader, e.g. "BayesianNN"), on an unreadable file, no or
    corrupt metadata, another kind, another format version or (with ``fields``) other
    state/action fields."""
    try:
        with np.load(Path(path), allow_pickle=False) as npz:
            arrays = {key: np.asarray(npz[key]) for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise ValueError(f"{path}: not a readable {name} file ({exc})") from exc
    if "metadata" not in arrays:
        raise ValueError(f"{path}: no metadata entry, not a {name} file")
    try:
        meta = json.loads(str(arrays.pop("metadata")))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: corrupt metadata ({exc})") from exc
    if not isinstance(meta, dict) or meta.get(kind_key) != kind:
        found = meta.get(kind_key) if isinstance(meta, dict) else None
        raise ValueError(f"{path}: a {found!r} model file, not a {kind!r} one")
    if meta.get("format_version") != version:
        raise ValueError(
            f"{path}: {name} file format version {meta.get('format_version')!r}, this code reads version {version}"
        )
    written_for = (tuple(meta.get("state_fields", ())), tuple(meta.get("action_fields", ())))
    if fields and written_for != (STATE_FIELDS, ACTION_FIELDS):
        raise ValueError(f"{path}: written for other state/action fields")
    return meta, arrays
