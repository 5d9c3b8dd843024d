"""One push through a robot driver, perceived as it goes, and what it leaves.

:class:`PushRun` is one push in progress through a :class:`~jenga_core.robot.player.RobotPlayer`:
the push frame and the fingertip's commanded target, one motion (or a ramp of them) a sample along
the policy's heading, the force read after every motion (the filter's lag undone,
:class:`~jenga_core.robot.force_filter.LagCompensated`) and the state estimated after every sample,
until the push ends (see :mod:`jenga_core.robot.game`). It leaves a :class:`RobotPush`: the record on
the estimated states, the estimates, and the ground truth (:class:`PushTruth`) where the driver has
it, kept apart for scoring.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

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
    ActionIndex,
    PushEnd,
    PushRecord,
    Sample,
    StateIndex,
)
from jenga_core.robot.estimator import BlockEstimator, half_turn
from jenga_core.robot.force_filter import LagCompensated
from jenga_core.robot.interface import GroundTruth, Motion, RobotObservation
from jenga_core.robot.transfer import TransferResult
from jenga_core.sim.blocks import BlockId

if TYPE_CHECKING:
    from jenga_core.robot.player import RobotPlayer

FrameHook = Callable[[RobotObservation, BlockEstimator], None]
"""Told every camera observation of a push and the estimator that has just seen it (a live
viewer: the image, ``estimator.last_labels`` and ``estimator.tracker`` for the overlay)."""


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


@dataclass(frozen=True, eq=False)
class Sensed:
    """One estimate: ``state`` (9,), the ``reading`` it came from, the perceived world pose (4,) and
    the truth (state (9,), world pose (4,), fingertip (3,), force (3,)) where there is one."""

    state: np.ndarray
    reading: RobotObservation
    pose: np.ndarray
    truth: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None


def true_state(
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


class PushRun:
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
        self.sensed: list[Sensed] = []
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

    def _sense(self) -> Sensed:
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
