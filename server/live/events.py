"""What a running session publishes, and the Protocol every live viewer implements.

Everything is in SI units and the world frame (metres, radians, newtons, seconds), except
where a field says otherwise. Publishers call sinks from the session's worker thread: a sink
must return quickly (copy what it needs, hand slow work to its own thread) and never raise
into the physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class BlockBox:
    """One block's box: ``size`` (3,) full extents along its body axes, metres."""

    layer: int
    position: int
    size: tuple[float, float, float]


@dataclass(frozen=True)
class TowerFrame:
    """The tower at one instant.

    ``positions`` (n_blocks, 3) block centres, metres, world frame; ``quaternions``
    (n_blocks, 4) block orientations (w, x, y, z), world frame; ``finger`` (3,) fingertip
    centre, metres; ``pushed`` the index of the block being pushed (layer-major, as
    ``TowerSim.block_positions``) or None; ``belief`` (n_concepts,) the current belief over
    concepts for the pushed block, or None; ``sim_time`` simulated seconds;
    ``stamp`` ``time.perf_counter()`` when the physics step that produced it ended.
    """

    positions: np.ndarray
    quaternions: np.ndarray
    finger: np.ndarray
    pushed: int | None
    belief: np.ndarray | None
    sim_time: float
    stamp: float


@dataclass(frozen=True)
class SampleEvent:
    """One 1 mm push sample of a run, as the robot observed it.

    ``run_id`` the trial-database run; ``push`` the push's ordinal within the run (0, 1, ...);
    ``sample`` the sample's index within its push; ``global_sample`` the sample's index within
    the run; ``force`` (fx, fy) in the push frame, newtons; ``displacement`` the pushed block's
    displacement along the push, metres; ``perturbation`` the tower perturbation p, metres;
    ``belief`` (n_concepts,) the belief after this sample, or None when no inference runs
    (exploration); ``concepts`` the concept names, in the order of ``belief``.
    """

    run_id: int
    push: int
    sample: int
    global_sample: int
    force: tuple[float, float]
    displacement: float
    perturbation: float
    belief: tuple[float, ...] | None
    concepts: tuple[str, ...]


class LiveSink(Protocol):
    """A live viewer: told of sessions, their frames, runs and their samples."""

    def session_opened(self, session_id: str, boxes: list[BlockBox], finger_radius: float) -> None:
        """A session's tower appeared (or was rebuilt: a new tower, a reset)."""

    def frame(self, session_id: str, frame: TowerFrame) -> None:
        """A new frame of that session's tower (at 20 Hz or more while it moves)."""

    def session_closed(self, session_id: str) -> None:
        """The session is gone: remove its tower."""

    def run_started(self, run_id: int, kind: str, session_id: str | None) -> None:
        """A job opened run ``run_id`` (kind: exploration, training, game, ...)."""

    def sample(self, event: SampleEvent) -> None:
        """A push sample of a running run."""

    def run_ended(self, run_id: int, status: str) -> None:
        """The run closed (finished, failed, cancelled)."""


@dataclass(frozen=True, eq=False)
class CameraEvent:
    """What a robot session's camera saw at one push sample of a run.

    ``run_id``, ``push``, ``sample`` and ``global_sample`` as in :class:`SampleEvent`; ``patch``
    (h, w, 3) uint8 RGB the crop of the camera image around the pushed block (pixels; 280x280);
    ``labels`` (h, w) int32 the segmenter's instance labels of it (0 the background);
    ``tracked`` (h, w) bool the pushed block's silhouette at the tracker's smoothed pose.
    """

    run_id: int
    push: int
    sample: int
    global_sample: int
    patch: np.ndarray
    labels: np.ndarray
    tracked: np.ndarray


@runtime_checkable
class CameraSink(Protocol):
    """A live viewer that shows robot sessions' camera images (rerun does; viser does not)."""

    def camera(self, event: CameraEvent) -> None:
        """A camera image of a running run (return quickly; never raise)."""


@runtime_checkable
class TowerBeliefSink(Protocol):
    """A live viewer that shows a game's belief over its tower (viser colours the blocks)."""

    def tower_belief(self, session_id: str, loose: np.ndarray) -> None:
        """That session's game believes ``loose``: P(loose) by block index (3 * layers,), NaN
        where nothing is believed (return quickly; never raise)."""


def camera_sinks(sink: object) -> list[CameraSink]:
    """The camera sinks behind ``sink``: itself if it is one, else those of a fan-out's ``sinks``."""
    if isinstance(sink, CameraSink):
        return [sink]
    return [s for s in getattr(sink, "sinks", ()) if isinstance(s, CameraSink)]


def tower_belief_sinks(sink: object) -> list[TowerBeliefSink]:
    """The tower-belief sinks behind ``sink``: itself if it is one, else those of a fan-out's ``sinks``."""
    if isinstance(sink, TowerBeliefSink):
        return [sink]
    return [s for s in getattr(sink, "sinks", ()) if isinstance(s, TowerBeliefSink)]
