"""The player of a robot game: pushes and transfers on the tower in front of a connected driver.

:class:`RobotPlayer` turns the driver's observations into the state ``s_t`` the controller sees
(the block's pose from the camera, the filtered force and the reported fingertip in the push frame,
the perturbation from the camera or the ground truth), moves the fingertip through free space
between pushes, runs each push (:class:`~jenga_core.robot.robot_push.PushRun`), lets the tower
settle and watches it (ground truth or the camera's silhouette). It is the machinery of
:func:`~jenga_core.robot.game.play_robot_game`, usable push by push.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from jenga_core.game.play import PlayConfig
from jenga_core.game.termination import Termination
from jenga_core.perception.perturbation import PerturbationEstimator, top_slot_pose
from jenga_core.perception.segment import Segmenter
from jenga_core.primitives.push import PushFrame, PushPolicy, PushTap
from jenga_core.primitives.records import (
    STATE_DIM,
    STATE_F,
    STATE_J,
    STATE_Q,
    ExtractionEnd,
    ExtractionRecord,
    PushEnd,
    PushRecord,
    StateIndex,
)
from jenga_core.robot.estimator import BlockEstimator
from jenga_core.robot.game_config import RobotGameConfig
from jenga_core.robot.interface import (
    Calibrated,
    EmergencyStop,
    FilteredForceSensor,
    GroundTruthSource,
    Motion,
    RigCalibration,
    Robot,
    RobotError,
)
from jenga_core.robot.robot_push import FrameHook, PushRun, RobotPush, Sensed, true_state
from jenga_core.robot.tower_watch import SilhouetteWatch, TruthWatch
from jenga_core.robot.transfer import (
    TransferPath,
    TransferResult,
    exit_point,
    keep_out_radius,
    outside,
    plan_transfer,
    run_transfer,
)
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.sensing import NoiseConfig
from jenga_core.sim.settle import SettleConfig


def _calibration(robot: Robot) -> RigCalibration:
    if not isinstance(robot, Calibrated):
        raise RobotError(
            f"{type(robot).__name__} cannot play games: it has no calibration() (the Calibrated protocol: "
            "the tower's design, the camera model and the fingertip radius)"
        )
    return robot.calibration()


class RobotPlayer:
    """Pushes and transfers on the tower in front of a connected driver, perceiving as it goes: the
    machinery of :func:`~jenga_core.robot.game.play_robot_game`, usable push by push (tests, measurements).

    ``robot``: a connected driver implementing :class:`Calibrated`; ``play``: the push primitive's
    settings (``play.push``) and the tower criteria (``play.termination``); ``segmenter``: any
    :class:`Segmenter`, or None for exact instance masks from the driver's ground truth (the upper
    bound of perception; needs ``capabilities.ground_truth``). Construction reads the robot once
    (the start of the tower watch); the fingertip must be outside the keep-out circle then.
    """

    def __init__(
        self,
        robot: Robot,
        play: PlayConfig | None = None,
        options: RobotGameConfig | None = None,
        segmenter: Segmenter | None = None,
    ) -> None:
        self.robot = robot
        self.play = play or PlayConfig()
        self.options = options or RobotGameConfig()
        self.calibration = _calibration(robot)
        self.spec: TowerSpec = self.calibration.spec
        self.source: GroundTruthSource | None = (
            robot if robot.capabilities.ground_truth and isinstance(robot, GroundTruthSource) else None
        )
        if segmenter is None and self.source is None:
            raise RobotError(
                f"{type(robot).__name__} has no ground truth, so exact masks cannot stand in for a segmenter: give one"
            )
        self.segmenter = segmenter
        cutoff = self.options.force_filter_cutoff
        if cutoff is None:
            cutoff = float(robot.force_filter_cutoff()) if isinstance(robot, FilteredForceSensor) else 0.0
        self.force_filter_cutoff = cutoff
        """Cut-off (Hz) of the force readings' low-pass filter, whose lag the force limit undoes."""
        self.estimator = BlockEstimator(self.calibration.camera, self.spec, segmenter, self.options.tracker)
        self.radius = keep_out_radius(
            self.spec, self.play.push, self.calibration.finger_radius, self.options.transfer.margin
        )
        n = len(self.spec.blocks)
        sd = self.options.perturbation_sd
        self._p_sd = NoiseConfig().position_sd / np.sqrt(max(n - 1, 1)) if sd is None else sd
        self._rng = np.random.default_rng(self.options.seed)
        camera_p = self.options.perturbation_source == "camera"
        if not camera_p and self.source is None:
            raise RobotError(
                f"{type(robot).__name__} has no ground truth to take the perturbation from: use the camera"
            )
        start = robot.observe(image=self.source is None or camera_p)
        self.perturbation: PerturbationEstimator | None = None
        """The camera's estimate of ``p``, against this first frame (the tower as the game found it)."""
        if camera_p:
            assert start.image is not None
            self.perturbation = PerturbationEstimator(
                self.calibration.camera, self.spec, start.image, self.options.perturbation
            )
        self.time0 = start.time
        self.time = start.time
        self.here = start.finger_position.copy()
        """The fingertip's last commanded position (world frame, metres)."""
        if not outside(self.here, self.radius):
            raise RobotError(
                f"the fingertip starts at {self.here.tolist()} m, inside the keep-out circle of radius "
                f"{self.radius:.3f} m about the tower: move it out (to its park pose) first"
            )
        self.watch: TruthWatch | None = None
        self.silhouette: SilhouetteWatch | None = None
        if self.source is not None:
            self.watch = TruthWatch(self.spec, self.source.truth(segmentation=False), self.play.termination)
        else:
            assert segmenter is not None and start.image is not None
            self.silhouette = SilhouetteWatch(
                self.calibration.camera, self.spec, segmenter, start.image, self.options.silhouette
            )
        self._exit: np.ndarray | None = None
        self.transfers: list[TransferResult] = []
        self.interrupted: PushRecord | None = None
        """The push an emergency stop cut short (its samples so far), or None."""

    # -- moving ------------------------------------------------------------------------
    def transfer_to(self, goal: np.ndarray, entry_direction: np.ndarray | None = None) -> TransferResult:
        """Move the fingertip through free space to ``goal`` (3,) (world, metres), coming in along
        ``entry_direction`` when the goal is near the tower (see :func:`plan_transfer`)."""
        path = self.plan(goal, entry_direction)
        result = run_transfer(self.robot, path, self.options.transfer)
        self._moved(result.stopped_at, result.seconds)
        self.transfers.append(result)
        if not result.blocked:
            self._exit = None if entry_direction is None else -np.asarray(entry_direction, dtype=float)
        return result

    def plan(self, goal: np.ndarray, entry_direction: np.ndarray | None = None) -> TransferPath:
        """The transfer from where the fingertip is now to ``goal``."""
        return plan_transfer(
            self.here,
            np.asarray(goal, dtype=float),
            self.radius,
            self.options.transfer,
            exit_direction=self._exit,
            entry_direction=entry_direction,
        )

    def retreat(self) -> TransferResult | None:
        """Back the fingertip out along the way it came in until it is outside the keep-out circle
        (at once after a push, as a robot retracts); None when it is outside already."""
        if self._exit is None or outside(self.here, self.radius):
            self._exit = None
            return None
        goal = exit_point(self.here, self._exit, self.radius)
        return self.transfer_to(goal)

    def park(self) -> TransferResult:
        """Bring the fingertip back to the calibration's park pose."""
        self.retreat()
        return self.transfer_to(self.calibration.park)

    def _moved(self, where: np.ndarray, seconds: float) -> None:
        self.here = np.asarray(where, dtype=float).copy()
        self.time += seconds

    def commanded(self, where: np.ndarray, way_out: np.ndarray) -> None:
        """The fingertip was sent to ``where`` (3,) inside the tower's reach; ``way_out`` (3,) is the
        direction it backs out along."""
        self.here = np.asarray(where, dtype=float).copy()
        self._exit = np.asarray(way_out, dtype=float).copy()

    # -- pushing -----------------------------------------------------------------------
    def push(
        self,
        block: BlockId,
        policy: PushPolicy,
        *,
        extract_displacement: float | None = None,
        goal_displacement: float | None = None,
        tap: PushTap | None = None,
        seen: FrameHook | None = None,
    ) -> RobotPush:
        """Push ``block`` with ``policy`` through the driver (see :mod:`jenga_core.robot.game`): transfer to
        the pre-contact pose, then one observation a sample until the policy retracts, the force
        (the filter's lag undone, read after every motion) passes the limit, the estimated ``q_x`` (and the fingertip's
        travel past the standoff) reaches ``extract_displacement`` or ``goal_displacement``, or the
        push has run ``max_travel``; then
        back out. An :class:`EmergencyStop` propagates, the push so far kept in
        :attr:`interrupted`."""
        if not 0 <= block.layer < self.spec.layers:
            raise ValueError(f"no block {block} in a tower of {self.spec.layers} layers")
        wall0 = time.perf_counter()
        self.interrupted = None
        run = PushRun(self, block, policy, tap, seen)
        self.retreat()
        transfer = self.transfer_to(run.frame.to_world(run.target), entry_direction=run.frame.axis)
        if transfer.blocked:
            self._exit = -run.frame.axis
            self.retreat()
            record = PushRecord(block.layer, int(block.position), PushEnd.NO_ACCESS, (), 0.0, 0.0, 0.0)
            no_states = np.zeros((0, STATE_DIM))
            return RobotPush(replace(record, wall_time=time.perf_counter() - wall0), no_states, None, transfer)
        self.estimator.begin_push(block, run.frame)
        try:
            end = run.drive(extract_displacement, goal_displacement)
        except EmergencyStop:
            self.interrupted = run.record(PushEnd.RETRACT, wall0)
            raise
        if end == PushEnd.EXTRACTABLE:
            self.estimator.gone(block)
            if self.perturbation is not None:
                self.perturbation.gone(block)
        else:
            self.estimator.moved(block, run.states()[-1][STATE_Q])
            if self.perturbation is not None and run.sensed:
                pose = run.sensed[-1].pose
                self.perturbation.moved(block, pose[:3], float(pose[3]))
        self.retreat()
        return RobotPush(run.record(end, wall0), run.states(), run.truth(), transfer)

    def sense(self, block: BlockId, frame: PushFrame, seen: FrameHook | None = None) -> Sensed:
        """Observe the robot and estimate the state ``s_t`` (9,) of ``block`` in ``frame`` from the
        observation alone; the truth beside it where the driver has it (see :mod:`jenga_core.robot.game`)."""
        need_image = self.segmenter is not None or seen is not None or self.perturbation is not None
        reading = self.robot.observe(image=need_image)
        self.time = reading.time
        truth = self.source.truth(segmentation=self.segmenter is None) if self.source is not None else None
        fingertip = (reading.finger_position, self.calibration.finger_radius)
        if self.segmenter is not None:
            assert reading.image is not None
            q = self.estimator.see_image(reading.image, fingertip)
        else:
            assert truth is not None and truth.segmentation is not None
            q = self.estimator.see_segmentation(truth.segmentation, fingertip)
        if seen is not None:
            seen(reading, self.estimator)
        s = np.empty(STATE_DIM)
        s[STATE_Q] = q
        s[STATE_F] = frame.vec_to_frame(reading.force)[:2]
        s[STATE_J] = frame.to_frame(reading.finger_position)[:2]
        s[StateIndex.P] = 0.0
        if self.perturbation is not None:
            assert reading.image is not None
            s[StateIndex.P] = self.perturbation.estimate(reading.image, exclude=block, fingertip=fingertip).p
        exact = None
        if truth is not None and self.watch is not None:
            p_true = self.watch.perturbation(truth, exclude=block)
            if self.perturbation is None:
                s[StateIndex.P] = p_true + self._rng.normal(0.0, self._p_sd) if self._p_sd > 0 else p_true
            exact = true_state(block, frame, truth, p_true)
        world = frame.to_world(q[:3])
        pose = np.array([world[0], world[1], world[2], frame.yaw + q[3]])
        return Sensed(s, reading, pose, exact)

    # -- the tower ---------------------------------------------------------------------
    def settle(self, config: SettleConfig) -> None:
        """Hold the fingertip where it is (outside the tower) until the tower is still: with ground
        truth, until every block has moved less than ``config.max_speed`` times the interval between
        two readings ``config.check_every`` apart (after ``config.min_time``), at most
        ``config.max_time``; without it (a real rig, whose camera cannot tell a block's speed to a
        millimetre a second), for ``config.max_time``."""
        waited = 0.0

        def hold(seconds: float) -> None:
            nonlocal waited
            self.robot.send(Motion(self.here, seconds))
            waited += seconds
            self.time = self.robot.observe(image=False).time

        if self.source is None:
            hold(config.max_time)
            return
        hold(max(config.min_time, config.check_every))
        last = self.source.truth(segmentation=False).block_positions
        while waited < config.max_time:
            hold(config.check_every)
            now = self.source.truth(segmentation=False).block_positions
            fastest = float(np.linalg.norm(now - last, axis=1).max()) / config.check_every
            last = now
            if fastest < config.max_speed:
                return

    def check(self) -> Termination | None:
        """The termination criterion that holds now, from ground truth or the camera, or None."""
        if self.watch is not None and self.source is not None:
            return self.watch.check(self.source.truth(segmentation=False))
        assert self.silhouette is not None
        image = self.robot.observe(image=True).image
        assert image is not None
        return self.silhouette.check(image)

    def extracted(self, block: BlockId, record: ExtractionRecord) -> None:
        """Told an extraction's outcome: a block laid in its slot gets its new reference pose."""
        self.estimator.gone(block)
        placed = record.end in (ExtractionEnd.PLACED, ExtractionEnd.TOWER_DISTURBED)
        if placed and self.watch is not None and self.source is not None:
            self.watch.placed(block, self.source.truth(segmentation=False))
        if placed and self.perturbation is not None and record.slot is not None:
            image = self.robot.observe(image=True).image
            assert image is not None
            position, yaw = top_slot_pose(self.spec, block, record.slot)
            self.perturbation.placed(block, image, position, yaw)
