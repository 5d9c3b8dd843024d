"""What a game's controller sees when it plays from the perceived state: the segmenter of the
camera patch, the observation noise measured for the perceived estimates, the metric keys of
their error, and the camera view handed to live viewers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from jenga_core.perception.classical import ClassicalSegmenter
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.segnet import SegNetSegmenter, load_segnet
from jenga_core.primitives.records import STATE_FIELDS

SegmenterName = Literal["exact", "classical", "segnet"]
"""How perception segments the camera patch: MuJoCo's exact instance masks (the upper bound of
perception), the OpenCV baseline, or the learned network (weights from a file)."""

PERCEIVED_OBSERVATION_STD: tuple[float, ...] = (
    2.62e-3,
    2.06e-3,
    5.5e-4,
    0.0306,
    0.147,
    0.0207,
    6.38e-5,
    1.11e-4,
    1.02e-4,
)
"""The observation noise (std, STATE_FIELDS order: q_x, q_y, q_z m, q_theta rad, f_x, f_y N, p m,
J_x, J_y m) the inference assumes when playing from perceived state: the RMS error of
:class:`~jenga_core.robot.perceived.PerceivedState`'s estimates against the truth with the learned
segmenter (the shipped SegNet weights) and the +-2 mm tracker window, measured by
``jenga_core.perception.calibration.measure_perception`` on the calibration towers (how:
jenga_core/DECISIONS.md, "Perceived observation noise")."""

PERCEPTION_KEYS = tuple(f"perceived_error_rms/{name}" for name in STATE_FIELDS)
"""Metric keys of a perception game run: per push (step = the push's ordinal in the run), the RMS
of the perceived estimate minus the truth over the push's observed states, per state field, SI."""


def segmenter_factory(name: SegmenterName, weights: Path | None = None) -> Callable[[], Segmenter | None]:
    """What makes a game's segmenter (one per game: the learned one is not thread-safe): ``exact``
    (None: MuJoCo's masks), ``classical`` or ``segnet`` (its weights read from ``weights`` now, so
    a bad file fails here with a ValueError naming it; each game gets its own network)."""
    if name == "exact":
        return lambda: None
    if name == "classical":
        return ClassicalSegmenter
    if name != "segnet":
        raise ValueError(f"unknown segmenter {name!r}")
    if weights is None:
        raise ValueError("the segnet segmenter needs its weights file")
    path = Path(weights)
    load_segnet(path)  # ValueError on a file it cannot read

    def make() -> Segmenter:
        return SegNetSegmenter(load_segnet(path)[0])

    return make


@dataclass(frozen=True, eq=False)
class CameraView:
    """What the robot's camera saw at one push sample, for live viewers.

    ``patch`` (280, 280, 3) uint8 RGB: the crop of the rig camera's image around the pushed block
    that the segmenter was handed; ``labels`` (280, 280) int32 its instance labels (0 the
    background); ``tracked`` (280, 280) bool the pushed block's silhouette at the tracker's
    smoothed pose; ``run_id`` the run, ``push`` the push's ordinal in the run, ``step`` the step
    within the push, ``sample`` the sample's index in the run (the order the monitor was told of
    samples in), ``block`` the pushed block's index (layer-major).
    """

    run_id: int
    push: int
    step: int
    sample: int
    block: int
    patch: np.ndarray
    labels: np.ndarray
    tracked: np.ndarray


CameraTap = Callable[[CameraView], None]


class KeepingPatch:
    """A :class:`Segmenter` that keeps the last patch it was handed (for the camera view)."""

    def __init__(self, inner: Segmenter) -> None:
        self.inner = inner
        self.patch: np.ndarray | None = None

    def segment(self, patch: np.ndarray) -> np.ndarray:
        self.patch = patch
        return self.inner.segment(patch)
