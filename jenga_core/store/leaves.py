"""The values inside a run's parameters, by dotted path: ``{"config": {"max_pushes": 8}}`` has the
leaf ``config.max_pushes`` = ``8``. The store writes them beside the parameters so that a filter
into a parameter (``config.max_pushes=8``) is an indexed equality, as a filter on a parameter is."""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from typing import Any

MAX_PATH = 400
MAX_VALUE = 2000
"""Leaves with a longer path or JSON text are not kept (nothing filters on them)."""


def leaves(params: Mapping[str, Any]) -> dict[str, str]:
    """Dotted path -> JSON text (sorted keys) of every value inside the parameters' objects,
    nested objects included (their members too); lists are values, not descended into."""
    return {path: text for path, text in _walk(params, "") if len(path) <= MAX_PATH and len(text) <= MAX_VALUE}


def _walk(value: Mapping[str, Any], prefix: str) -> Iterator[tuple[str, str]]:
    for key, item in value.items():
        if not isinstance(item, Mapping):
            continue
        for inner, leaf in item.items():
            path = f"{prefix}{key}.{inner}"
            yield path, json.dumps(leaf, sort_keys=True)
        yield from _walk({f"{key}.{k}": v for k, v in item.items() if isinstance(v, Mapping)}, prefix)
