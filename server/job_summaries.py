"""The result documents of finished jobs: what each kind of experiment returns, summarised as
the JSON a job keeps as its result (the games' summary lives with the games, in
``jenga_core.experiments``).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from jenga_core.game.records import summarize


def exploration_summary(runs: Any) -> dict[str, Any]:
    return asdict(summarize(runs))


def training_summary(result: Any) -> dict[str, Any]:
    _model, report, folder = result
    doc = asdict(report)
    doc["model"] = folder.name
    return doc


def evaluation_summary(result: Any) -> dict[str, Any]:
    curve, cells = result
    return {
        "expected_max": curve.expected_max,
        "oracle_max": curve.oracle_max,
        "samples_to_90": curve.samples_to_90,
        "samples_to_90_oracle": curve.samples_to_90_oracle,
        "points": [asdict(p) for p in curve.points],
        "cells": len(cells),
    }
