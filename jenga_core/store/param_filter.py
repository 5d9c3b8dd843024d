"""A run filter on one parameter as people type it: ``KEY=VALUE`` (the CLI's ``--param``, the
API's ``param``). A dotted KEY reads into a nested parameter (``config.max_pushes=8``)."""

from __future__ import annotations

import json


def parse_param_filter(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` as ``(KEY, VALUE)``, VALUE read as JSON (``8``, ``true``, ``"a"``), else kept as
    the string it is; ValueError without ``=`` or with an empty KEY."""
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise ValueError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        return key, raw
