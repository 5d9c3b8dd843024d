"""Tracking the pushed block through a push: segment each frame, pick the block's segment, score
template candidates and smooth them with the HMM (:mod:`jenga_core.perception.hmm`).

The output, the block's world pose per frame (centre (3,) metres and yaw radians), is what the
concept inference takes in place of the simulation's ground truth.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from jenga_core.perception.camera import PATCH_SIZE, Camera, crop_patch, patch_offset
from jenga_core.perception.hmm import ForwardViterbi, HMMConfig, finger_gap, grid_window, keep_best, penetration
from jenga_core.perception.layout import Slot, layout_centre
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.templates import BlockTemplate, occluder_mask
from jenga_core.sim.blocks import BlockId


@dataclass(frozen=True)
class TrackerConfig:
    """How the pushed block is tracked. Windows are in grid cells each side of the last estimate."""

    hmm: HMMConfig = field(default_factory=HMMConfig)
    window: tuple[int, int, int] = (1, 1, 2)
    """Search half-widths (x, y, theta) in cells around the last estimate: +-2 mm along the push,
    +-2 mm across, +-6 degrees. The probe advances 1 mm a sample (``PushConfig.step_length``), so
    +-2 mm holds a pushed block; a wider window (it was +-6 mm) lets a segment that merged the block
    with a neighbour drag the estimate 6 mm a frame away from the block, from which the track
    rarely recovers (``jenga bench perception``, learned segmenter, 18 pushes of towers 0-5:
    median error at the end of pushes 2.7 mm with +-6 mm, 2.1 mm with +-2 mm; worst push 32 mm, 6 mm)."""
    penetration_tolerance: float = 0.0005
    """Overlap with a layer neighbour's footprint (metres) still taken as touching, not penetrating."""
    use_fingertip: bool = True
    """Hold the block against the fingertip when frames come with one; False tracks from the camera
    alone (the fingertip ignored), as the supplement's tracker does."""
    finger_tolerance: float = 0.001
    """How deep (metres) the fingertip may seem to enter the block's footprint: the grid's 2 mm
    and the fingertip's measured pose. Beyond it a state penetrates the fingertip."""
    finger_slack: float = 0.002
    """How far (metres) a block the fingertip has reached may lie from it. Only the fingertip moves
    a block: once it has advanced into the block (where it rested and where it was last seen), the
    block goes with it, so states further than this from the fingertip are implausible (the segment
    alone let merged segments pull the track ahead of the fingertip by 10-20 mm, never to come back)."""
    recovery_window: tuple[int, int, int] = (8, 3, 3)
    """Search half-widths (cells) used when :attr:`window` holds no plausible state: the track is
    lost (it lags or leads the fingertip), and is found again within +-16 mm, +-6 mm, +-9 degrees."""
    pick_overlap: float = 0.5
    """A segment is the block's when this share of its area lies in the predicted silhouette."""
    pick_dilate: int = 3
    """Pixels the predicted silhouette is grown by before picking segments."""
    patch_size: int = PATCH_SIZE

    def __post_init__(self) -> None:
        if min(self.window) < 0 or min(self.recovery_window) < 0:
            raise ValueError(f"window half-widths must be >= 0 cells, got {self.window}, {self.recovery_window}")
        if any(r < w for r, w in zip(self.recovery_window, self.window, strict=True)):
            raise ValueError(f"recovery_window {self.recovery_window} must hold window {self.window}")
        if self.finger_tolerance < 0 or self.finger_slack < 0:
            raise ValueError("finger_tolerance and finger_slack must be >= 0 metres")
        if not 0.0 < self.pick_overlap <= 1.0:
            raise ValueError(f"pick_overlap must be in (0, 1], got {self.pick_overlap}")
        if self.pick_dilate < 0 or self.patch_size <= 0:
            raise ValueError("pick_dilate must be >= 0 and patch_size > 0")


Fingertip = tuple[np.ndarray, float]
"""The robot's fingertip at a frame: its centre (3,) metres, world frame, and its radius, metres."""


@dataclass(frozen=True, eq=False)
class TrackedPose:
    """The pushed block's estimated pose in one frame: ``position`` (3,) metres and ``yaw`` radians
    in the world frame, and ``state`` (3,) the layer-frame ``(x, y, theta)`` it came from."""

    position: np.ndarray
    yaw: float
    state: np.ndarray


class PushTracker:
    """Tracks one block through the frames of one push.

    ``camera``: the camera of the frames; ``slots``: the tower's nominal layout
    (:func:`~jenga_core.perception.layout.nominal_slots`); ``block``: the pushed block; ``segmenter``:
    any :class:`Segmenter` (only needed for :meth:`add_image`); ``start``: the block's layer-frame
    state at the start (default its slot); ``absent``: indices of blocks no longer in the tower.
    Neighbours and occluders are taken at their slots. Not thread-safe.
    """

    def __init__(
        self,
        camera: Camera,
        slots: Sequence[Slot],
        block: BlockId,
        segmenter: Segmenter | None = None,
        *,
        config: TrackerConfig | None = None,
        start: np.ndarray | None = None,
        absent: Iterable[int] = (),
    ) -> None:
        self.config = config or TrackerConfig()
        self.camera = camera
        self.segmenter = segmenter
        self.slot = slots[block.index]
        gone = set(absent)
        self.centre = layout_centre(slots)
        size = self.config.patch_size
        shape = (size, size)
        self.offset = patch_offset(camera, self.centre, size)
        occluder = occluder_mask(camera, list(slots), self.slot, self.offset, shape, absent=gone)
        self.template = BlockTemplate(self.slot, camera, self.offset, shape, occluder)
        self.neighbours = [
            (self.slot.to_layer(other.position, other.yaw), other.dims.length, other.dims.width)
            for other in _layer_neighbours(slots, self.slot, gone)
        ]
        self._estimate = np.zeros(3) if start is None else np.asarray(start, dtype=float)
        self._start = self._estimate.copy()
        self.viterbi = ForwardViterbi(self.config.hmm)
        self.observed: list[np.ndarray] = []
        """The picked segment (h, w) bool of each frame."""
        self.touched = False
        """Whether the fingertip has reached the block in this push: from then on the block moves
        with it (the push primitive only advances), so states away from it are implausible."""
        self.recoveries: list[int] = []
        """The frames whose candidates came from :attr:`TrackerConfig.recovery_window`."""

    # -- frames -------------------------------------------------------------------------
    def add_image(self, image: np.ndarray, fingertip: Fingertip | None = None) -> None:
        """Add a camera frame (H, W, 3) uint8: crop the patch, segment it, then :meth:`add_labels`."""
        if self.segmenter is None:
            raise ValueError("add_image needs a segmenter; give one or call add_labels")
        patch, _ = crop_patch(image, self.camera, self.centre, self.config.patch_size)
        self.add_labels(self.segmenter.segment(patch), fingertip)

    def add_labels(self, labels: np.ndarray, fingertip: Fingertip | None = None) -> None:
        """Add a frame already segmented: instance labels (h, w) int of the patch, 0 background.
        ``fingertip``: where the robot's fingertip is at this frame (its own pose), which rules
        out states that penetrate it or that it has pushed but lie away from it."""
        cands = self.candidates(self._estimate, fingertip)
        anchor = self._estimate
        if self.recoveries and self.recoveries[-1] == len(self.viterbi.candidates):
            # found again: pick the segment where the block can be, not where the track was
            anchor = cands[int(np.argmin(np.linalg.norm(cands[:, :2] - anchor[:2], axis=1)))]
        observed = self.pick_segment(labels, anchor)
        scores = self.template.score(observed, cands)
        cands, scores = keep_best(cands, scores, self.config.hmm.n_best)
        self.viterbi.add(cands, scores)
        self.observed.append(observed)
        self._estimate = self.viterbi.best

    def pick_segment(self, labels: np.ndarray, state: np.ndarray | None = None) -> np.ndarray:
        """The pushed block's segment (h, w) bool: the union of the segments lying mostly inside its
        silhouette predicted at ``state`` (3,) (default the last estimate), else the segment
        overlapping it most."""
        predicted = self.template.mask(self._estimate if state is None else state).astype(np.uint8)
        if self.config.pick_dilate:
            k = 2 * self.config.pick_dilate + 1
            predicted = np.asarray(cv2.dilate(predicted, np.ones((k, k), np.uint8)), dtype=np.uint8)
        inside = labels[predicted.astype(bool)]
        if inside.size == 0:
            return np.zeros(labels.shape, bool)
        n = int(labels.max()) + 1
        area = np.bincount(labels.ravel(), minlength=n)
        inter = np.bincount(inside.ravel(), minlength=n)
        area[0] = inter[0] = 0
        share = np.divide(inter, area, out=np.zeros(n), where=area > 0)
        chosen = np.flatnonzero(share >= self.config.pick_overlap)
        if chosen.size == 0:
            if inter.max() == 0:
                return np.zeros(labels.shape, bool)
            chosen = np.array([int(np.argmax(inter))])
        return np.isin(labels, chosen)

    def candidates(self, centre: np.ndarray, fingertip: Fingertip | None = None) -> np.ndarray:
        """Plausible grid states (n, 3) in the search window around ``centre`` (3,), the last
        estimate: none penetrates a layer neighbour or the fingertip, and, once the fingertip has
        reached the block (advanced into it at its start and at its last estimate; :attr:`touched`),
        none lies further than ``finger_slack`` from it.
        With none in :attr:`TrackerConfig.window`, those of the recovery window (the frame is
        counted in :attr:`recoveries`); never empty (with none at all, the least implausible)."""
        finger = None
        if fingertip is not None and self.config.use_fingertip:
            position, radius = fingertip
            local = self.slot.to_layer(np.asarray(position, dtype=float), self.slot.yaw)[:2]
            if not self.touched:
                # reached: the fingertip is inside the block both where it rested and where it was
                # last seen (either alone is fooled by a start or a track that is off)
                gaps = self._finger_gap(np.stack([self._start, centre]), local, radius)
                self.touched = bool(np.all(gaps < 0.0))
            finger = (local, radius, self.touched)
        for recovering, half in enumerate((self.config.window, self.config.recovery_window)):
            cands = grid_window(centre, half, self.config.hmm)
            excess = self._implausibility(cands, finger)
            ok = excess <= 0.0
            if ok.any():
                if recovering:
                    self.recoveries.append(len(self.viterbi.candidates))
                return cands[ok]
        return cands[[int(np.argmin(excess))]]

    def _finger_gap(self, states: np.ndarray, local: np.ndarray, radius: float) -> np.ndarray:
        return finger_gap(states, self.slot.dims.length, self.slot.dims.width, local, radius)

    def _implausibility(self, cands: np.ndarray, finger: tuple[np.ndarray, float, bool] | None) -> np.ndarray:
        """How far (metres, (n,)) each state is beyond the plausible; <= 0 where plausible."""
        depth = penetration(cands, self.slot.dims.length, self.slot.dims.width, self.neighbours)
        excess = depth - self.config.penetration_tolerance
        if finger is not None:
            local, radius, pushed = finger
            gap = self._finger_gap(cands, local, radius)
            excess = np.maximum(excess, -gap - self.config.finger_tolerance)
            if pushed:
                excess = np.maximum(excess, gap - self.config.finger_slack)
        return excess

    # -- results ------------------------------------------------------------------------
    def states(self) -> np.ndarray:
        """The smoothed layer-frame states (T, 3) of every frame so far."""
        return self.viterbi.path()

    def argmax_states(self) -> np.ndarray:
        """Each frame's best-scoring candidate (T, 3), unsmoothed (for comparison)."""
        return np.stack([c[0] for c in self.viterbi.candidates]) if self.viterbi.candidates else np.zeros((0, 3))

    def track(self) -> list[TrackedPose]:
        """The smoothed world poses of the block, one per frame."""
        states = self.states()
        if len(states) == 0:
            return []
        centres, yaws = self.slot.to_world(states)
        return [TrackedPose(centres[i], float(yaws[i]), states[i]) for i in range(len(states))]

    def overlay(self, state: np.ndarray) -> np.ndarray:
        """The silhouette (h, w) bool of a state, for drawing on the patch."""
        return self.template.mask(state)


def _layer_neighbours(slots: Sequence[Slot], slot: Slot, absent: set[int]) -> list[Slot]:
    return [
        s for s in slots if s.block.layer == slot.block.layer and s.block != slot.block and s.block.index not in absent
    ]


def track_push(
    images: Iterable[np.ndarray],
    camera: Camera,
    slots: Sequence[Slot],
    block: BlockId,
    segmenter: Segmenter,
    *,
    config: TrackerConfig | None = None,
    start: np.ndarray | None = None,
) -> list[TrackedPose]:
    """Smoothed world poses of ``block`` over a push's camera frames (H, W, 3) uint8, one per frame."""
    tracker = PushTracker(camera, slots, block, segmenter, config=config, start=start)
    for image in images:
        tracker.add_image(image)
    return tracker.track()
