"""The camera's estimate of a pushed block's pose: the perception core of every robot session.

:class:`BlockEstimator` turns camera frames into the block part ``q = (q_x, q_y, q_z, q_theta)`` of
the state (records.STATE_FIELDS, push frame, metres and radians). It knows what a real robot
knows: the tower's design (:func:`~jenga_core.perception.layout.nominal_slots` of a
:class:`~jenga_core.sim.blocks.TowerSpec`), the calibrated camera
(:class:`~jenga_core.perception.camera.Camera`) and the push frame the robot aims with. Each frame
is cropped to the 280x280 patch around the tower, segmented (any
:class:`~jenga_core.perception.segment.Segmenter`) or given as an exact instance segmentation (the
upper bound of perception, from a driver's ground truth), and the pushed block tracked by a
:class:`~jenga_core.perception.tracker.PushTracker`: the estimate at a frame is the end of the
Viterbi path over the push's frames so far (online, smoothed by the HMM). The tracked layer-frame
pose goes to the world through the block's nominal slot and then to the push frame. The tracker is
planar: ``q_z`` is the slot's nominal height.

The frames come from anywhere: :class:`~jenga_core.robot.perceived.PerceivedState` renders them
from a simulation, :func:`~jenga_core.robot.game.play_robot_game` takes them from a driver's
:class:`~jenga_core.robot.interface.RobotObservation`. Blocks marked :meth:`~BlockEstimator.gone`
(taken out of their slots) are left out of the later pushes' occluders and neighbours; blocks
marked :meth:`~BlockEstimator.moved` (pushed, left where the push put them) are taken where they
were last seen instead of at their slots (a block pushed out 15 mm in front of its neighbour hides a
different part of it: with the neighbour's occluder at its slot, the neighbour's track drifts by
several millimetres).

Not thread-safe: one estimator per session thread.
"""

from __future__ import annotations

import numpy as np

from jenga_core.perception.camera import Camera, crop_patch
from jenga_core.perception.layout import Slot, nominal_slots
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.tracker import Fingertip, PushTracker, TrackerConfig
from jenga_core.primitives.push import PushFrame
from jenga_core.sim.blocks import BlockId, TowerSpec


def half_turn(angle: float) -> float:
    """``angle`` (radians) wrapped to [-pi/2, pi/2): a block looks the same turned by pi."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


class BlockEstimator:
    """Estimates the pushed block's ``q`` (4,) in the push frame from camera frames (see the module
    docstring).

    ``camera``: the pinhole model of the frames; ``spec``: the tower's design, standing at the
    origin; ``segmenter``: any :class:`Segmenter` of the 280x280 patch, or None when the frames come
    as exact instance segmentations (:meth:`see_segmentation`). Call :meth:`begin_push` before each
    push's first frame. ``tracker`` is the present push's tracker and ``last_labels`` the last
    frame's patch labels (280, 280) int (for overlays).
    """

    def __init__(
        self,
        camera: Camera,
        spec: TowerSpec,
        segmenter: Segmenter | None = None,
        tracker: TrackerConfig | None = None,
    ) -> None:
        self.camera = camera
        self.spec = spec
        self.segmenter = segmenter
        self.tracker_config = tracker or TrackerConfig()
        self.slots: list[Slot] = nominal_slots(spec)
        """The tower's nominal layout (``slots[BlockId.index]``), world frame."""
        self.known: list[Slot] = list(self.slots)
        """Where each block is taken to be: its slot, or where it was last seen (:meth:`moved`)."""
        self.absent: set[int] = set()
        """Indices (``BlockId.index``) of blocks no longer in the tower."""
        self.tracker: PushTracker | None = None
        self.last_labels: np.ndarray | None = None
        self.block: BlockId | None = None
        self.frame: PushFrame | None = None

    def slot(self, block: BlockId) -> Slot:
        """The nominal slot of ``block`` (world frame)."""
        return self.slots[block.index]

    def slot_frame(self, block: BlockId) -> PushFrame:
        """The push frame a robot aims with when it knows only the design: origin under the slot's
        centre on the table, x along the slot's long axis."""
        slot = self.slot(block)
        return PushFrame(np.array([slot.position[0], slot.position[1], 0.0]), slot.yaw)

    def begin_push(self, block: BlockId, frame: PushFrame) -> None:
        """A push of ``block`` in push frame ``frame`` begins: a fresh tracker from where the block
        is taken to be (its slot, or where an earlier push left it: :meth:`moved`)."""
        self.block = block
        self.frame = frame
        slot, known = self.slots[block.index], self.known[block.index]
        self.tracker = PushTracker(
            self.camera,
            [*self.known[: block.index], slot, *self.known[block.index + 1 :]],
            block,
            self.segmenter,
            config=self.tracker_config,
            start=slot.to_layer(known.position, known.yaw),
            absent=self.absent,
        )

    def gone(self, block: BlockId) -> None:
        """``block`` has left its slot for good (extracted, or pushed out for extraction)."""
        self.absent.add(block.index)

    def moved(self, block: BlockId, q: np.ndarray) -> None:
        """``block`` stays where its push left it: at ``q`` (4,), its last estimate in the present
        push frame; later pushes take it there (at its slot's height) as occluder and neighbour."""
        if self.frame is None or self.block != block:
            raise ValueError(f"moved({block}) outside its push: call it before the next begin_push")
        slot = self.slots[block.index]
        centre = self.frame.to_world(np.array([q[0], q[1], 0.0]))
        self.known[block.index] = Slot(
            block, np.array([centre[0], centre[1], slot.position[2]]), self.frame.yaw + float(q[3]), slot.dims
        )

    def see_image(self, image: np.ndarray, fingertip: Fingertip | None = None) -> np.ndarray:
        """Add a camera frame (H, W, 3) uint8 RGB: crop, segment, track; the block's ``q`` (4,).
        ``fingertip``: the robot's fingertip at the frame (centre (3,) world, metres; radius),
        which the tracker holds the block against (:meth:`PushTracker.candidates`)."""
        if self.segmenter is None:
            raise ValueError("BlockEstimator.see_image needs a segmenter; give one or use see_segmentation")
        tracker = self._tracker()
        patch, _ = crop_patch(image, self.camera, tracker.centre, tracker.config.patch_size)
        return self.see_labels(self.segmenter.segment(patch), fingertip)

    def see_segmentation(self, segmentation: np.ndarray, fingertip: Fingertip | None = None) -> np.ndarray:
        """Add an exact instance segmentation of a camera frame, (H, W) int, each pixel's block index
        (``BlockId.index``) or -1 for anything else; the block's ``q`` (4,)."""
        tracker = self._tracker()
        labels, _ = crop_patch(np.asarray(segmentation) + 1, self.camera, tracker.centre, tracker.config.patch_size)
        return self.see_labels(labels, fingertip)

    def see_labels(self, labels: np.ndarray, fingertip: Fingertip | None = None) -> np.ndarray:
        """Add a segmented patch, instance labels (280, 280) int, 0 background; the block's ``q`` (4,)."""
        tracker, frame = self._tracker(), self.frame
        assert frame is not None  # set with the tracker
        self.last_labels = labels
        tracker.add_labels(labels, fingertip)
        state = tracker.states()[-1]
        centres, yaws = tracker.slot.to_world(state)
        local = frame.to_frame(centres[0])
        return np.array([local[0], local[1], tracker.slot.position[2], half_turn(float(yaws[0]) - frame.yaw)])

    def _tracker(self) -> PushTracker:
        if self.tracker is None or self.frame is None:
            raise ValueError("no push has begun: call begin_push first")
        return self.tracker
