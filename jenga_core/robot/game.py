"""A whole Jenga game through any robot driver: the rig of a robot session.

:func:`play_robot_game` is :func:`jenga_core.game.play.play_game` for a
:class:`~jenga_core.robot.interface.Robot` instead of a :class:`~jenga_core.sim.tower.TowerSim`:
the same game loop (:class:`~jenga_core.game.play.GameLoop`: choose an untried block at random
from the tower seed, push it under the controller's policy, let the tower settle and check it,
extract and place it once it is out past the trigger, settle and check again) on a
:class:`RobotRig`, the same records (:class:`~jenga_core.game.play.GameRecord`, so the store, the
recorder and Table 1 take them unchanged), but everything the game knows comes through the driver:

- **Aiming**: from the driver's :class:`~jenga_core.robot.interface.RigCalibration` (the tower's
  design, the camera, the fingertip): each push's frame is the block's nominal slot (origin under
  the slot's centre on the table, x along the block), its pre-contact pose ``standoff`` short of
  the block's end face, at the slot's height.
- **Moving**: a free-space transfer (:mod:`jenga_core.robot.transfer`) to the pre-contact pose,
  guarded (contact on the way in means ``NO_ACCESS``); then each sample is one
  :class:`~jenga_core.robot.interface.Motion`, the next 1 mm fingertip target along the policy's
  heading (``PushConfig.step_length``, as the push primitive computes it), held for the step's
  length over ``PushConfig.speed`` (plus ``settle_time``); after the push the fingertip backs out
  along the push axis to the keep-out circle at once, as a robot retracts.
- **Seeing and feeling**: after every motion ``robot.observe()``; the state ``s_t`` the controller
  sees is estimated from that observation alone: ``q`` from the camera image
  (:class:`~jenga_core.robot.estimator.BlockEstimator`: segment, template match, Viterbi), ``f``
  the robot's filtered force rotated into the push frame, ``J`` its reported fingertip in the push
  frame, ``p`` (the tower's perturbation) from the camera image too
  (:class:`~jenga_core.perception.perturbation.PerturbationEstimator`: every other block aligned
  against the game's first frame, the pushed block, the fingertip and the blocks moved, taken out or
  laid on top accounted for). ``RobotGameConfig.perturbation_source = "truth"`` takes it from the
  ground truth plus Gaussian noise instead (the sensing layer's model, as
  :class:`~jenga_core.robot.perceived.PerceivedState` has it), for drivers with ground truth.
- **Deciding on the estimates**: the force limit, the extraction trigger and the push's length
  (commanded travel) are decided on the readings and estimates, as a real robot must. The force
  limit is a guarded move: after every motion of a sample the force is read (``observe(image=False)``)
  and the sample stops at the first reading above ``PushConfig.force_limit`` (as the push primitive
  checks every physics step), on the in-plane force with the sensor filter's lag undone
  (:class:`LagCompensated`: the first-order filter's equation solved for its input, the filter's
  cut-off from the driver, :class:`~jenga_core.robot.interface.FilteredForceSensor`, or
  ``RobotGameConfig.force_filter_cutoff``). The
  filtered reading itself lags a stuck block's climbing force by the filter's time constant (32 ms
  at 5 Hz, two and a half 12.5 ms samples): tripped on it, the limit let the true force reach 2 to
  3 N (the stuck blocks' break-free range) before the fingertip stopped. The state's ``f`` stays
  the filtered reading (the paper's "low-pass filtered measurement"). The trigger needs the estimated
  ``q_x`` at it *and* the fingertip's commanded travel past the standoff at it too (a block is not
  out further than the fingertip pushed it), the travel by ``RobotGameConfig.handover_margin``
  beyond it (an off-centre push turns the block, whose centre then travels less than the
  fingertip): a camera estimate running a few millimetres ahead (the learned segmenter's, on a
  high block) no longer hands over to a gripper that cannot grasp.
- **Extract/place**: through the driver's :class:`~jenga_core.robot.interface.Manipulator`, into a
  top slot drawn as ``play_game`` draws it. A driver without one ends the game at the first
  extractable block (:attr:`RobotGameEnd.NO_MANIPULATOR`).
- **Watching the tower**: from ground truth when the driver has it (``capabilities.ground_truth``:
  the paper's criteria, :class:`~jenga_core.robot.tower_watch.TruthWatch`), else from the camera
  (the tower's silhouette, :class:`~jenga_core.robot.tower_watch.SilhouetteWatch`).
- **Stopping**: an :class:`~jenga_core.robot.interface.EmergencyStop` (``robot.stop()`` from any
  thread) ends the game at the next motion or reading: the record holds the pushes and extractions
  completed before it (:attr:`RobotGameEnd.EMERGENCY_STOP`); the push it cut short is kept apart
  (:attr:`RobotGameRecord.interrupted`), never in the pushes. Any other exception (a cancel raised
  by the caller's ``tap`` or listener, a failure of the code around the robot) first backs the
  fingertip out of the tower from where the robot reports it and parks it, then goes on; an
  emergency stop is the one exit that does not move the robot.

Records carry what the robot knew: a :class:`~jenga_core.primitives.records.Sample`'s ``state`` and
``next_state`` are the estimates, its ``block_pose`` the perceived pose (world frame), its
``finger_position`` the reported fingertip and its ``wrist_force`` the filtered force. Where the
driver has ground truth, the true states and poses are kept apart, for scoring only:
:attr:`RobotGameRecord.truths` (one :class:`PushTruth` a push), and
:meth:`RobotGameRecord.truth_record` gives the game with the samples' world-frame fields set to
the truth (the store's ground-truth columns).

Threads: call it from the thread that owns the robot (the emulated rig: the one that connected it);
``robot.stop()`` may come from any thread.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Literal

import numpy as np

from jenga_core.game.play import (
    GameController,
    GameListener,
    GameLoop,
    GameRecord,
    NoGameListener,
    PlayConfig,
)
from jenga_core.game.termination import Termination
from jenga_core.perception.perturbation import PerturbationConfig, PerturbationEstimator, top_slot_pose
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.tracker import TrackerConfig
from jenga_core.primitives.push import (
    CONTACT_MARGIN,
    PushConfig,
    PushFrame,
    PushObservation,
    PushPolicy,
    PushTap,
    perturbation_tripped,
)
from jenga_core.primitives.records import (
    ACTION_DIM,
    RETRACT_THRESHOLD,
    STATE_DIM,
    STATE_F,
    STATE_J,
    STATE_Q,
    ActionIndex,
    ExtractionEnd,
    ExtractionRecord,
    PushEnd,
    PushRecord,
    Sample,
    StateIndex,
)
from jenga_core.robot.estimator import BlockEstimator, half_turn
from jenga_core.robot.interface import (
    Calibrated,
    EmergencyStop,
    FilteredForceSensor,
    GroundTruth,
    GroundTruthSource,
    Manipulator,
    Motion,
    RigCalibration,
    Robot,
    RobotError,
    RobotObservation,
)
from jenga_core.robot.tower_watch import SilhouetteConfig, SilhouetteWatch, TruthWatch
from jenga_core.robot.transfer import (
    TransferConfig,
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

MAX_HANDOVER_MARGIN = 0.01
"""Largest :attr:`RobotGameConfig.handover_margin` a game accepts, metres."""

FrameHook = Callable[[RobotObservation, BlockEstimator], None]
"""Told every camera observation of a push and the estimator that has just seen it (a live
viewer: the image, ``estimator.last_labels`` and ``estimator.tracker`` for the overlay)."""


class LagCompensated:
    """The force before a first-order low-pass filter, estimated from its filtered readings.

    The filter obeys ``tau dy/dt + y = x`` (``tau = 1 / (2 pi cutoff)``: the reading ``y`` follows the
    force ``x`` with a lag of ``tau`` while it climbs at a steady rate), so each reading ``y_k`` at
    time ``t_k`` gives ``x_k = y_k + tau (y_k - y_{k-1}) / (t_k - t_{k-1})``. It undoes the lag and
    amplifies the reading's own noise by about ``tau / (t_k - t_{k-1})`` times its step-to-step change
    (measured on the emulated rig, 5 Hz, readings 2 ms apart: the sensor's white noise again, 0.05 N a
    component). ``cutoff`` 0: no filter, the readings are the force. Forces (3,) newtons, any frame.
    """

    def __init__(self, cutoff: float) -> None:
        if not (np.isfinite(cutoff) and cutoff >= 0):
            raise ValueError(f"the force filter's cut-off must be >= 0 Hz, got {cutoff}")
        self.tau = 0.0 if cutoff == 0 else 1.0 / (2.0 * np.pi * cutoff)
        self._last: tuple[np.ndarray, float] | None = None
        self._estimate = np.zeros(3)

    def start(self, force: np.ndarray, t: float) -> np.ndarray:
        """Begin from the reading ``force`` at ``t`` seconds (taken as steady: the estimate is the
        reading); returns the estimate."""
        self._last = (np.asarray(force, dtype=float).copy(), float(t))
        self._estimate = self._last[0].copy()
        return self._estimate.copy()

    def update(self, force: np.ndarray, t: float) -> np.ndarray:
        """The estimate (3,) after the reading ``force`` at ``t``; a reading no later than the last
        (the same sample read again) leaves it as it was. Without :meth:`start`, this starts."""
        y = np.asarray(force, dtype=float)
        if self._last is None:
            return self.start(y, t)
        last, t_last = self._last
        if t <= t_last:
            return self._estimate.copy()
        self._estimate = y + self.tau * (y - last) / (t - t_last)
        self._last = (y.copy(), float(t))
        return self._estimate.copy()


class RobotGameEnd(enum.StrEnum):
    """Why a robot game ended."""

    TERMINATED = "terminated"
    """A termination criterion held (``GameRecord.termination`` says which)."""
    EMERGENCY_STOP = "emergency_stop"
    """The robot was emergency-stopped."""
    NO_MANIPULATOR = "no_manipulator"
    """A block was out far enough to extract, and the driver has no gripper (no Manipulator)."""
    ROBOT_ERROR = "robot_error"
    """The driver refused something (a :class:`RobotError` other than a stop); ``reason`` says what."""


def termination_for(end: RobotGameEnd) -> Termination:
    """The ``GameRecord.termination`` of a game that ended otherwise than by a termination
    criterion (``end`` not ``TERMINATED``): the game layer's member of the same name."""
    if end == RobotGameEnd.TERMINATED:
        raise ValueError("a game ended by a termination criterion has that criterion as its termination")
    return Termination(end.value)


@dataclass(frozen=True)
class RobotGameConfig:
    """What a robot game needs beyond :class:`~jenga_core.game.play.PlayConfig` (SI units)."""

    transfer: TransferConfig = field(default_factory=TransferConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    silhouette: SilhouetteConfig = field(default_factory=SilhouetteConfig)
    """The camera's toppled-tower check, for drivers without ground truth."""
    perturbation_source: Literal["camera", "truth"] = "camera"
    """Where the state's ``p`` comes from: the camera (:class:`PerturbationEstimator`, as a real
    robot must) or the driver's ground truth plus noise (``perturbation_sd``)."""
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    """The camera's perturbation estimator."""
    perturbation_sd: float | None = None
    """Noise (metres) on the perturbation ``p`` taken from ground truth; None: the sensing layer's
    ``NoiseConfig.position_sd / sqrt(n_blocks - 1)``."""
    seed: int = 0
    """Seed of that noise."""
    reset: bool = True
    """Reset a resettable driver to the tower of ``tower_seed`` before the game."""
    park: bool = True
    """Bring the fingertip back to the park pose at the end (not after an emergency stop)."""
    motions_per_sample: int = 1
    """Motions a push sample is sent as: 1 sends the next 1 mm target at once, held for the
    sample's duration (the servo's own dynamics shape the move); more ramp the target linearly
    over that many motions of equal duration (as the sim session's push primitive ramps it every
    physics step). The force limit is checked after each (the guarded move)."""
    handover_margin: float = 0.0
    """Metres beyond the extraction trigger that the fingertip must have travelled past its
    standoff before a push hands over to extract/place (the estimated ``q_x`` must reach the
    trigger too). A push off the block's centre turns the block, so the contact point travels
    further than the block's centre, and a hand-over on the fingertip's travel alone can leave
    the block short of the gripper (jenga_core/DECISIONS.md, "Robot game settings")."""
    force_filter_cutoff: float | None = None
    """Cut-off (Hz) of the first-order low-pass filter on the driver's force readings, whose lag the
    force limit undoes (:class:`LagCompensated`); None: the driver's own
    (:class:`~jenga_core.robot.interface.FilteredForceSensor`), or 0 for a driver that does not say
    (its readings taken as the force itself)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.handover_margin) and 0.0 <= self.handover_margin <= MAX_HANDOVER_MARGIN):
            raise ValueError(
                f"RobotGameConfig.handover_margin must be 0 to {MAX_HANDOVER_MARGIN} m, got {self.handover_margin}"
            )
        if self.motions_per_sample < 1:
            raise ValueError(f"RobotGameConfig.motions_per_sample must be >= 1, got {self.motions_per_sample}")
        cutoff = self.force_filter_cutoff
        if cutoff is not None and not (np.isfinite(cutoff) and cutoff >= 0):
            raise ValueError(f"RobotGameConfig.force_filter_cutoff must be >= 0 Hz, got {cutoff}")
        if self.perturbation_source not in ("camera", "truth"):
            raise ValueError(
                f"RobotGameConfig.perturbation_source must be 'camera' or 'truth', got {self.perturbation_source!r}"
            )
        if self.perturbation_sd is not None and not (np.isfinite(self.perturbation_sd) and self.perturbation_sd >= 0):
            raise ValueError(f"RobotGameConfig.perturbation_sd must be >= 0 m, got {self.perturbation_sd}")


@dataclass(frozen=True, eq=False)
class PushTruth:
    """The ground truth of one push, for scoring only, in the push's own frame.

    ``states`` (T + 1, 9): the true ``s_0 .. s_T`` (records.STATE_FIELDS, push frame, SI) at the
    moments the estimates were made; ``block_poses`` (T + 1, 4): the block's world pose
    ``(x, y, z, theta_z)``; ``finger_positions`` (T + 1, 3) metres and ``forces`` (T + 1, 3) newtons
    (unfiltered), world frame.
    """

    states: np.ndarray
    block_poses: np.ndarray
    finger_positions: np.ndarray
    forces: np.ndarray


@dataclass(frozen=True, eq=False)
class RobotPush:
    """One push through a driver: its ``record`` (estimated states), the estimates ``estimates``
    (T + 1, 9) of ``s_0 .. s_T``, the ``truth`` where the driver has it, and the ``transfer`` that
    brought the fingertip to the pre-contact pose."""

    record: PushRecord
    estimates: np.ndarray
    truth: PushTruth | None
    transfer: TransferResult | None

    def errors(self) -> np.ndarray:
        """``estimate - truth`` of every state, (T + 1, 9); (0, 9) without truth or samples."""
        if self.truth is None or len(self.estimates) == 0:
            return np.zeros((0, STATE_DIM))
        return np.asarray(self.estimates - self.truth.states)


@dataclass(frozen=True, eq=False)
class RobotGameRecord(GameRecord):
    """A :class:`GameRecord` played through a driver, with how it ended and the truth kept apart.

    ``end`` and ``reason``: why it ended (``termination`` holds the criterion when ``end`` is
    ``TERMINATED``, else :func:`termination_for`; ``reason`` is empty for a plain termination, or
    says why the fingertip was not parked after it); ``truths``: one :class:`PushTruth` a push (None
    without ground truth or samples); ``estimates``: the estimated ``s_0 .. s_T`` of each push
    (T + 1, 9); ``interrupted``: the push an emergency stop cut short (its samples so far), not in
    ``pushes``; ``transfers``: every transfer move of the game, in order; ``ground_truth``: whether
    the driver gave it. ``sim_time`` is the robot's clock over the game.
    """

    end: RobotGameEnd = RobotGameEnd.TERMINATED
    reason: str = ""
    truths: tuple[PushTruth | None, ...] = ()
    estimates: tuple[np.ndarray, ...] = ()
    interrupted: PushRecord | None = None
    transfers: tuple[TransferResult, ...] = ()
    ground_truth: bool = False

    def errors(self) -> np.ndarray:
        """``estimate - truth`` of every state of every push with truth, (n, 9), SI units."""
        rows = [est - truth.states for est, truth in zip(self.estimates, self.truths, strict=True) if truth is not None]
        return np.vstack(rows) if rows else np.zeros((0, STATE_DIM))

    def truth_record(self) -> GameRecord:
        """The game with each sample's ``block_pose``, ``finger_position`` and ``wrist_force`` set to
        the ground truth after the step (the store's ground-truth columns); the states stay the
        estimates. Raises ValueError without ground truth."""
        if not self.ground_truth:
            raise ValueError("this robot game has no ground truth: its driver gave none")
        pushes = []
        for record, truth in zip(self.pushes, self.truths, strict=True):
            if truth is None:
                pushes.append(record)
                continue
            samples = tuple(
                replace(
                    s,
                    block_pose=truth.block_poses[k + 1].copy(),
                    finger_position=truth.finger_positions[k + 1].copy(),
                    wrist_force=truth.forces[k + 1].copy(),
                )
                for k, s in enumerate(record.samples)
            )
            pushes.append(replace(record, samples=samples))
        return GameRecord(
            tower_seed=self.tower_seed,
            spec=self.spec,
            pushes=tuple(pushes),
            extractions=self.extractions,
            score=self.score,
            expected_max=self.expected_max,
            termination=self.termination,
            belief_traces=self.belief_traces,
            sim_time=self.sim_time,
            wall_time=self.wall_time,
        )


def _next_target(target: np.ndarray, action: np.ndarray, config: PushConfig) -> np.ndarray:
    """The fingertip's next target (push frame, (3,) metres): ``step_length`` along heading ``phi``,
    its contact location sliding towards ``w`` by at most ``max_lateral_rate`` (the push
    primitive's rule)."""
    phi, w = float(action[0]), float(action[1])
    new = target.copy()
    new[0] += config.step_length * np.cos(phi)
    lateral_goal = w + config.step_length * np.sin(phi)
    new[1] += np.clip(lateral_goal - target[1], -config.max_lateral_rate, config.max_lateral_rate)
    return new


def _action(action: np.ndarray) -> np.ndarray:
    out = np.asarray(action, dtype=float).reshape(ACTION_DIM)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"policy returned a non-finite action {out!r}")
    return out


def _calibration(robot: Robot) -> RigCalibration:
    if not isinstance(robot, Calibrated):
        raise RobotError(
            f"{type(robot).__name__} cannot play games: it has no calibration() (the Calibrated protocol: "
            "the tower's design, the camera model and the fingertip radius)"
        )
    return robot.calibration()


@dataclass(frozen=True, eq=False)
class _Sensed:
    """One estimate: ``state`` (9,), the ``reading`` it came from, the perceived world pose (4,) and
    the truth (state (9,), world pose (4,), fingertip (3,), force (3,)) where there is one."""

    state: np.ndarray
    reading: RobotObservation
    pose: np.ndarray
    truth: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None


def _true_state(
    block: BlockId, frame: PushFrame, truth: GroundTruth, p: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The true state (9,) of ``block`` in ``frame`` with perturbation ``p``, its world pose (4,), the
    fingertip (3,) and the unfiltered force (3,)."""
    pos, yaw = truth.block_positions[block.index], float(truth.block_yaws[block.index])
    q = frame.to_frame(pos)
    f = frame.vec_to_frame(truth.force)
    j = frame.to_frame(truth.finger_position)
    state = np.array([q[0], q[1], q[2], half_turn(yaw - frame.yaw), f[0], f[1], p, j[0], j[1]])
    pose = np.array([pos[0], pos[1], pos[2], yaw])
    return state, pose, np.array(truth.finger_position, dtype=float), np.array(truth.force, dtype=float)


class _PushRun:
    """One push in progress through a :class:`RobotPlayer`: its frame, commanded target and logs."""

    def __init__(
        self, player: RobotPlayer, block: BlockId, policy: PushPolicy, tap: PushTap | None, seen: FrameHook | None
    ) -> None:
        self.player, self.block, self.policy, self.tap, self.seen = player, block, policy, tap, seen
        cfg = player.play.push
        self.config = cfg
        self.frame = player.estimator.slot_frame(block)
        slot, dims = player.estimator.slot(block), player.spec.block(block)
        radius = player.calibration.finger_radius
        half_w = dims.width / 2 - radius - CONTACT_MARGIN
        self.lo, self.hi = -half_w, half_w
        w0 = float(np.clip(policy.start(block), self.lo, self.hi))
        self.target = np.array([-(dims.length / 2 + radius + cfg.standoff), w0, float(slot.position[2])])
        """The fingertip's commanded position, push frame, metres."""
        self.start_x = float(self.target[0])
        self.max_steps = round(cfg.max_travel / cfg.step_length)
        self.samples: list[Sample] = []
        self.sensed: list[_Sensed] = []
        self.peak = 0.0
        """The push's peak in-plane force estimate, N (``PushRecord.max_force``)."""
        self.force = LagCompensated(player.force_filter_cutoff)

    def drive(self, extract_displacement: float | None, goal_displacement: float | None) -> PushEnd:
        """Sense ``s_0``, then step until the push ends; returns how it ended."""
        cfg = self.config
        first = self._sense()
        state = first.state
        p0 = float(state[StateIndex.P])
        self.force.start(first.reading.force, first.reading.time)
        if self.max_steps <= 0:
            return PushEnd.MAX_DISTANCE
        while True:
            obs = PushObservation(
                self.block, len(self.samples), state, float(self.target[0] - self.start_x), float(state[StateIndex.Q_X])
            )
            action = _action(self.policy.act(obs))
            if self.tap is not None:
                self.tap(obs, action)
            if action[ActionIndex.V] >= RETRACT_THRESHOLD:
                return PushEnd.RETRACT
            phi = float(np.clip(action[0], -cfg.max_heading, cfg.max_heading))
            action = np.array([phi, float(np.clip(action[1], self.lo, self.hi)), 0.0])
            state, force = self._step(state, action)
            end = self._ended(state, force, p0, extract_displacement, goal_displacement)
            if end is not None:
                return end

    def _ended(
        self, state: np.ndarray, force: float, p0: float, extract_displacement: float | None, goal: float | None
    ) -> PushEnd | None:
        """How the push ends after a sample that left the estimate ``state`` (9,) and the peak force
        ``force`` (N), the perturbation having started at ``p0`` (m); None while it goes on."""
        cfg = self.config
        # the fingertip cannot have pushed the block further than it went past the standoff
        reach = float(self.target[0] - self.start_x) - cfg.standoff
        margin = self.player.options.handover_margin
        if force > cfg.force_limit:
            return PushEnd.FORCE_LIMIT
        if extract_displacement is not None and min(state[StateIndex.Q_X], reach - margin) >= extract_displacement:
            return PushEnd.EXTRACTABLE
        if perturbation_tripped(cfg, p0, float(state[StateIndex.P])):
            return PushEnd.PERTURBATION
        if goal is not None and min(state[StateIndex.Q_X], reach) >= goal:
            return PushEnd.GOAL
        if len(self.samples) >= self.max_steps:
            return PushEnd.MAX_DISTANCE
        return None

    def _step(self, state: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, float]:
        """One sample: the motions to the next target, each followed by a force reading (the sample
        stops at the first estimate above the force limit), the observation, the record. Returns
        the estimated next state (9,) and the sample's peak in-plane force estimate (N, the lag
        undone: :class:`LagCompensated`)."""
        cfg, player = self.config, self.player
        new_target = _next_target(self.target, action, cfg)
        duration = float(np.linalg.norm(new_target - self.target)) / cfg.speed + cfg.settle_time
        n = player.options.motions_per_sample
        reached, force = new_target, 0.0
        for k in range(1, n + 1):
            goal = self.target + k / n * (new_target - self.target)
            player.robot.send(Motion(self.frame.to_world(goal), duration / n))
            reading = player.robot.observe(image=False)
            force = max(force, self._in_plane(reading))
            if force > cfg.force_limit:
                reached = goal
                break
        player.commanded(self.frame.to_world(reached), -self.frame.axis)
        self.target = reached
        sensed = self._sense()
        reading = sensed.reading
        force = max(force, self._in_plane(reading))
        self.peak = max(self.peak, force)
        self.samples.append(
            Sample(
                step=len(self.samples),
                state=state,
                action=action,
                next_state=sensed.state,
                block_pose=sensed.pose,
                finger_position=reading.finger_position.copy(),
                wrist_force=reading.force.copy(),
                time=reading.time,
            )
        )
        return sensed.state, force

    def _in_plane(self, reading: RobotObservation) -> float:
        """The in-plane force (N) of ``reading`` with the filter's lag undone."""
        f = self.force.update(reading.force, reading.time)
        return float(np.hypot(f[0], f[1]))

    def _sense(self) -> _Sensed:
        sensed = self.player.sense(self.block, self.frame, self.seen)
        self.sensed.append(sensed)
        return sensed

    def states(self) -> np.ndarray:
        """The estimates of ``s_0 .. s_T`` (T + 1, 9)."""
        return np.array([s.state for s in self.sensed]).reshape(-1, STATE_DIM)

    def truth(self) -> PushTruth | None:
        rows = [s.truth for s in self.sensed if s.truth is not None]
        if not rows or len(rows) != len(self.sensed):
            return None
        states, poses, fingers, forces = (np.array(x) for x in zip(*rows, strict=True))
        return PushTruth(states, poses, fingers, forces)

    def record(self, end: PushEnd, wall0: float) -> PushRecord:
        last = self.sensed[-1].state if self.sensed else np.zeros(STATE_DIM)
        return PushRecord(
            layer=self.block.layer,
            position=int(self.block.position),
            end=end,
            samples=tuple(self.samples),
            displacement=float(last[StateIndex.Q_X]),
            max_force=self.peak,
            perturbation=float(last[StateIndex.P]),
            wall_time=time.perf_counter() - wall0,
        )


class RobotPlayer:
    """Pushes and transfers on the tower in front of a connected driver, perceiving as it goes: the
    machinery of :func:`play_robot_game`, usable push by push (tests, measurements).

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
        """Push ``block`` with ``policy`` through the driver (see the module docstring): transfer to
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
        run = _PushRun(self, block, policy, tap, seen)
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

    def sense(self, block: BlockId, frame: PushFrame, seen: FrameHook | None = None) -> _Sensed:
        """Observe the robot and estimate the state ``s_t`` (9,) of ``block`` in ``frame`` from the
        observation alone; the truth beside it where the driver has it (see the module docstring)."""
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
            exact = _true_state(block, frame, truth, p_true)
        world = frame.to_world(q[:3])
        pose = np.array([world[0], world[1], world[2], frame.yaw + q[3]])
        return _Sensed(s, reading, pose, exact)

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


def play_robot_game(
    robot: Robot,
    controller: GameController,
    config: PlayConfig | None = None,
    listener: GameListener | None = None,
    expected_max: int | None = None,
    *,
    tower_seed: int,
    segmenter: Segmenter | None = None,
    options: RobotGameConfig | None = None,
    tap: PushTap | None = None,
    seen: FrameHook | None = None,
) -> RobotGameRecord:
    """Play one game with ``controller`` on the tower in front of ``robot`` (connected, owned by
    this thread; see the module docstring).

    ``tower_seed`` seeds the block choice and the top slots (as in ``play_game``) and names the
    tower: a resettable driver is first reset to that tower (``options.reset``); a real rig plays
    the tower its operator built. ``config``: the push primitive (``config.push``), the extraction
    trigger (``config.extract.trigger_displacement``), the termination criteria and the push budget
    (``max_pushes``); its tower, physics and settle settings are the driver's business and unused
    here. ``segmenter``: the camera's segmenter, None for exact masks from the driver's ground
    truth. ``tap`` is told each push step, ``seen`` each camera observation of a push. The
    ``listener`` hears the game as from ``play_game``. A :class:`RobotError` before the game
    starts (not connected, no calibration) propagates; during it, it ends the game (``end``).
    """
    config = config or PlayConfig()
    options = options or RobotGameConfig()
    wall0 = time.perf_counter()
    if options.reset and robot.capabilities.resettable:
        robot.reset(tower_seed)
    player = RobotPlayer(robot, config, options, segmenter)
    game = _RobotGame(player, controller, config, listener or NoGameListener(), tower_seed, tap=tap, seen=seen)
    game.play()
    record = game.record(expected_max, time.perf_counter() - wall0)
    game.events.game_ended(record)
    return record


class NoManipulatorError(RobotError):
    """A block is out far enough to extract, and the driver has no gripper (no Manipulator)."""


class RobotRig:
    """The :class:`~jenga_core.game.rig.GameRig` of a robot session: the primitives through a
    :class:`RobotPlayer` (pushes perceived as they go, transfers, the tower watched from ground
    truth or the camera) and the driver's :class:`~jenga_core.robot.interface.Manipulator`; settling
    is the player's hold-and-watch (:meth:`RobotPlayer.settle`, with ``play.settle``). It keeps every
    :class:`RobotPush` it made in :attr:`pushed`."""

    def __init__(self, player: RobotPlayer, settle: SettleConfig | None, seen: FrameHook | None = None) -> None:
        self.player = player
        self.settle_config = settle
        self.seen = seen
        robot = player.robot
        self.manipulator = robot if isinstance(robot, Manipulator) else None
        self.pushed: list[RobotPush] = []

    @property
    def spec(self) -> TowerSpec:
        return self.player.spec

    @property
    def time(self) -> float:
        return self.player.time

    def push(
        self, block: BlockId, policy: PushPolicy, *, extract_displacement: float, tap: PushTap | None
    ) -> PushRecord:
        done = self.player.push(block, policy, extract_displacement=extract_displacement, tap=tap, seen=self.seen)
        self.pushed.append(done)
        return done.record

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        if self.manipulator is None:
            raise NoManipulatorError(
                f"block {block} is out far enough to extract, and {type(self.player.robot).__name__} has no "
                "gripper (it does not implement Manipulator.extract_place)"
            )
        extraction = self.manipulator.extract_place(block, slot)
        self.player.extracted(block, extraction)
        return extraction

    def settle(self) -> None:
        if self.settle_config is not None:
            self.player.settle(self.settle_config)

    def check(self) -> Termination | None:
        return self.player.check()


class _RobotGame:
    """The state of one game in :func:`play_robot_game`: the game loop on a :class:`RobotRig`, and
    how the game ended beyond the termination criteria."""

    def __init__(
        self,
        player: RobotPlayer,
        controller: GameController,
        config: PlayConfig,
        events: GameListener,
        seed: int,
        *,
        tap: PushTap | None,
        seen: FrameHook | None,
    ) -> None:
        self.player, self.seed = player, seed
        self.rig = RobotRig(player, config.settle, seen)
        self.loop = GameLoop(self.rig, controller, seed, config, events, tap=tap)
        self.events = events
        self.end, self.reason = RobotGameEnd.TERMINATED, ""
        self.interrupted: PushRecord | None = None

    def play(self) -> None:
        """Play until a termination holds or the game ends otherwise (``end``)."""
        try:
            self.loop.play()
        except EmergencyStop as stop:
            self.end, self.reason, self.interrupted = RobotGameEnd.EMERGENCY_STOP, str(stop), self.player.interrupted
            self.loop.keep_pushed()
            return
        except NoManipulatorError as err:
            self.end, self.reason = RobotGameEnd.NO_MANIPULATOR, str(err)
            self.loop.keep_pushed()
            return
        except RobotError as err:
            self.end, self.reason = RobotGameEnd.ROBOT_ERROR, f"{type(err).__name__}: {err}"
            self.loop.keep_pushed()
            return
        except BaseException as exc:
            # not the robot's doing: a cancel raised by the caller's tap or listener, or a failure
            # of the code around the robot, perhaps with the fingertip inside the tower
            self._leave_safely(exc)
            raise
        if self.player.options.park:
            try:
                self.player.park()
            except RobotError as err:  # the game itself is over and recorded: say why it is not parked
                self.reason = f"not parked: {type(err).__name__}: {err}"

    def _leave_safely(self, exc: BaseException) -> None:
        """Before ``exc`` goes on: back the fingertip out of the tower from where the robot says it
        is, and park it (``options.park``); what stopped that is added to ``exc`` as a note."""
        player = self.player
        try:
            player.here = np.asarray(player.robot.observe(image=False).finger_position, dtype=float).copy()
            if player.options.park:
                player.park()
            else:
                player.retreat()
        except RobotError as err:
            exc.add_note(f"the fingertip was not backed out of the tower: {type(err).__name__}: {err}")

    def record(self, expected_max: int | None, wall_time: float) -> RobotGameRecord:
        loop, player = self.loop, self.player
        termination = loop.termination if self.end == RobotGameEnd.TERMINATED else termination_for(self.end)
        if termination is None:  # the loop ends with a termination or another end
            raise AssertionError("a robot game ended without a reason")
        base = loop.record(expected_max, player.time - player.time0, wall_time)
        pushed = self.rig.pushed[: len(loop.pushes)]
        played = {f.name: getattr(base, f.name) for f in fields(GameRecord)}
        played["termination"] = termination
        return RobotGameRecord(
            **played,
            end=self.end,
            reason=self.reason,
            truths=tuple(p.truth for p in pushed),
            estimates=tuple(p.estimates for p in pushed),
            interrupted=self.interrupted,
            transfers=tuple(player.transfers),
            ground_truth=player.source is not None,
        )
