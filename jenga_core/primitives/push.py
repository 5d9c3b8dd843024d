"""The push primitive: move to a pre-contact pose, then advance 1 mm a step, up to 45 mm.

At every step a :class:`PushPolicy` chooses the action ``a_t = (phi, w, v)`` from the state;
each step yields one :class:`~jenga_core.primitives.records.Sample`. A force limit makes the
robot retract by itself, so a stuck block is never shoved until the tower falls.
:func:`push` drives a :class:`SteppedPush` with a policy; a caller that chooses each action
from outside (a reinforcement-learning environment) drives one itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from jenga_core.primitives.extract import protrusion
from jenga_core.primitives.records import (
    ACTION_DIM,
    RETRACT_THRESHOLD,
    ActionIndex,
    PushEnd,
    PushRecord,
    Sample,
    StateIndex,
)
from jenga_core.sim.blocks import BlockId
from jenga_core.sim.tower import TowerSim


@dataclass(frozen=True)
class PushConfig:
    """How the push primitive moves (SI units)."""

    step_length: float = 0.001
    """Finger travel per sample: 1 mm."""
    max_travel: float = 0.045
    """Finger travel at most per push: 45 mm."""
    speed: float = 0.08
    """Finger speed while advancing, m/s (12 simulated ms a 1 mm sample). The first-contact impact
    on a loose block grows with it: peaks of 0.3 N at 50 mm/s, 0.45 N at 80, 0.57 N at 100,
    against 0.09 N of sliding friction and the 1.2 N force limit."""
    settle_time: float = 0.0
    """Extra time to wait after each 1 mm before sampling, s."""
    force_limit: float = 1.2
    """In-plane force (N) at which the robot retracts by itself: above the first-contact
    impact peak, below the force that breaks a stuck block free."""
    standoff: float = 0.004
    """Gap between fingertip and block face at the pre-contact pose, metres: a push begins
    with a few samples out of contact (the paper's "no block" phase)."""
    max_heading: float = 0.35
    """Largest heading |phi| accepted, radians."""
    max_lateral_rate: float = 0.001
    """Largest change of contact location per step, metres."""
    max_perturbation_rise: float | None = None
    """End the push (``PushEnd.PERTURBATION``) once the tower's perturbation ``p`` (the state's
    measured or estimated mean displacement of the other blocks) has risen this far, metres, above
    its value when the push began: the rest of the tower is moving with the block, which is how
    a loaded block drags the light top section before the force limit trips. Nothing touches the
    tower before contact, so the rise counts only what the push did. None: no such stop (the
    exploration policy's push, the movability probe)."""
    retract_distance: float = 0.003
    retract_time: float = 0.01
    force_check_every: int = 1
    """Physics steps between force-limit checks."""

    def __post_init__(self) -> None:
        rise = self.max_perturbation_rise
        if rise is not None and not (np.isfinite(rise) and rise > 0):
            raise ValueError(f"PushConfig.max_perturbation_rise must be > 0 m or None, got {rise}")


@dataclass(frozen=True)
class PushObservation:
    """What a policy sees before choosing a step: the state vector and where it stands.

    ``state`` has shape (9,) (``records.STATE_FIELDS``); ``step`` counts samples so far;
    ``travel`` is the finger's travel along the push axis so far, metres.
    """

    block: BlockId
    step: int
    state: np.ndarray
    travel: float
    displacement: float


PushTap = Callable[[PushObservation, np.ndarray], None]
"""Told each step of a push: the observation the policy saw and the action (3,) it chose."""


class PushPolicy(Protocol):
    """Chooses where a push starts and each step's action ``(phi, w, v)``."""

    def start(self, block: BlockId) -> float:
        """The contact location ``w`` (metres across the face) of the pre-contact pose."""
        ...

    def act(self, obs: PushObservation) -> np.ndarray:
        """The action ``(phi, w, v)`` for this step, shape (3,); ``v >= 0.5`` retracts."""
        ...


@dataclass
class ConstantPush:
    """A policy that pushes straight at a fixed contact location, never retracting."""

    phi: float = 0.0
    w: float = 0.0

    def start(self, block: BlockId) -> float:
        return self.w

    def act(self, obs: PushObservation) -> np.ndarray:
        return np.array([self.phi, self.w, 0.0])


class PushFrame:
    """The push frame: origin under the block's centre at the start, on the table top
    (z = 0), x along the push, z up. A block's ``q_z`` is so its height above the table."""

    def __init__(self, origin: np.ndarray, yaw: float) -> None:
        self.origin = origin.copy()
        self.yaw = yaw
        c, s = np.cos(yaw), np.sin(yaw)
        self.axis = np.array([c, s, 0.0])
        self.lateral = np.array([-s, c, 0.0])

    def to_frame(self, point: np.ndarray) -> np.ndarray:
        """World point (3,) -> push-frame coordinates (3,)."""
        d = point - self.origin
        return np.array([d @ self.axis, d @ self.lateral, d[2]])

    def vec_to_frame(self, vec: np.ndarray) -> np.ndarray:
        return np.array([vec @ self.axis, vec @ self.lateral, vec[2]])

    def to_world(self, local: np.ndarray) -> np.ndarray:
        return self.origin + local[0] * self.axis + local[1] * self.lateral + local[2] * np.array([0, 0, 1.0])


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def observe(sim: TowerSim, block: BlockId, frame: PushFrame) -> np.ndarray:
    """The state vector ``s_t`` (9,) of ``block`` in the push frame (records.STATE_FIELDS)."""
    pose = sim.block_pose(block)
    q_local = frame.to_frame(pose.position)
    theta = _wrap(pose.yaw - frame.yaw)
    f = frame.vec_to_frame(sim.finger_force())
    j = frame.to_frame(sim.finger_position())
    p = sim.tower_perturbation(exclude=block)
    return np.array([q_local[0], q_local[1], q_local[2], theta, f[0], f[1], p, j[0], j[1]])


def pre_contact(sim: TowerSim, block: BlockId, w: float, config: PushConfig) -> tuple[PushFrame, np.ndarray]:
    """The push frame and the fingertip's pre-contact position (world, (3,)) for a push at
    contact location ``w`` (metres across the face) on the block's negative end face."""
    pose = sim.block_pose(block)
    frame = PushFrame(np.array([pose.position[0], pose.position[1], 0.0]), pose.yaw)
    half = sim.spec.block(block).length / 2
    local = np.array([-(half + sim.finger.radius + config.standoff), w, pose.position[2]])
    return frame, frame.to_world(local)


def perturbation_tripped(config: PushConfig, p0: float, p: float) -> bool:
    """Whether the perturbation ``p`` (m) has risen past ``config.max_perturbation_rise`` above ``p0``,
    its value when the push began (never without a limit). The block out far enough to extract
    wins over this stop: the push is over either way, and the extraction takes the block away."""
    limit = config.max_perturbation_rise
    return limit is not None and p - p0 > limit


CONTACT_MARGIN = 0.0005
"""Metres kept between the fingertip's edge and the edge of the block face it pushes."""


def contact_limits(sim: TowerSim, block: BlockId) -> tuple[float, float]:
    """The contact locations ``(lo, hi)`` (metres across the face) the fingertip can push
    ``block`` at: half the block's width less the fingertip's radius and :data:`CONTACT_MARGIN`."""
    half = sim.spec.block(block).width / 2 - sim.finger.radius - CONTACT_MARGIN
    return -half, half


def push(
    sim: TowerSim,
    block: BlockId,
    policy: PushPolicy,
    config: PushConfig | None = None,
    *,
    extract_displacement: float | None = None,
    min_protrusion: float | None = None,
    goal_displacement: float | None = None,
    tap: PushTap | None = None,
) -> PushRecord:
    """Push ``block`` along its long axis, one 1 mm sample at a time.

    The probe moves through free space to the pre-contact pose (a kinematic transfer: it
    is outside the tower's footprint or at a block's face the whole way), then advances:
    each step it takes ``(phi, w, v)`` from ``policy``, moves 1 mm along heading ``phi``
    (against the push axis) while sliding its contact location towards ``w``, and records
    a sample. It ends when the policy retracts, the finger has travelled
    ``config.max_travel``, the in-plane force passes ``config.force_limit`` (checked every
    physics step), the block is out by ``extract_displacement`` (and, given ``min_protrusion``, its
    far end out of the tower's footprint by that much, measured along its slot:
    :func:`~jenga_core.primitives.extract.protrusion`; a block whose push began out of its slot
    or that turned is pushed on, within the push's travel, until the gripper can take it) or
    ``goal_displacement``.
    The probe then backs off and returns to its park position. ``tap``, when given, is told
    each step's observation and the action taken (a live viewer, a progress bar).

    This is a :class:`SteppedPush` driven by ``policy`` until it ends.
    """
    config = config or PushConfig()
    _check_block(sim, block)
    wall0 = time.perf_counter()
    with SteppedPush(
        sim,
        block,
        policy.start(block),
        config,
        extract_displacement=extract_displacement,
        min_protrusion=min_protrusion,
        goal_displacement=goal_displacement,
    ) as stepped:
        while stepped.end is None:
            obs = stepped.observation()
            action = _as_action(policy.act(obs), "policy returned")
            if tap is not None:
                tap(obs, action)
            stepped.step(action)
        record = stepped.finish()
    return replace(record, wall_time=time.perf_counter() - wall0)


class SteppedPush:
    """One push of ``block``, driven one sample at a time: the push primitive itself
    (:func:`push` drives one with a policy), for callers that choose each action from outside,
    such as a reinforcement-learning environment.

    Construction puts the simulation ``in_motion`` and moves the probe to the pre-contact pose
    for contact location ``w`` (metres across the face, clipped to :func:`contact_limits`); if
    that pose is blocked, the probe is parked again and :attr:`end` is ``NO_ACCESS``. While
    :attr:`end` is None, each :meth:`step` takes an action ``(phi, w, v)`` and either retracts
    (``v >= 0.5``) or advances 1 mm and records a :class:`Sample`. Once it has ended,
    :meth:`finish` backs the finger off, parks it, leaves ``in_motion`` and returns the
    :class:`PushRecord`; :meth:`abandon` leaves ``in_motion`` with the finger where it is. Nothing
    else may step the simulation meanwhile. Used as a context manager, it leaves ``in_motion``
    on the way out if neither was called (an exception).

    Attributes: :attr:`state` the present state ``s_t`` (9,); :attr:`samples` the samples so far;
    :attr:`end` how the push ended, or None; :attr:`peak` the largest in-plane force so far (N);
    :attr:`frame` the push frame; :attr:`target` the finger's target in the push frame (3,), metres.
    """

    def __init__(
        self,
        sim: TowerSim,
        block: BlockId,
        w: float,
        config: PushConfig | None = None,
        *,
        extract_displacement: float | None = None,
        min_protrusion: float | None = None,
        goal_displacement: float | None = None,
    ) -> None:
        config = config or PushConfig()
        _check_block(sim, block)
        self.sim = sim
        self.block = block
        self.config = config
        self.extract_displacement = extract_displacement
        self.min_protrusion = min_protrusion
        self.goal_displacement = goal_displacement
        self.samples: list[Sample] = []
        self.end: PushEnd | None = None
        self.peak = 0.0
        self._max_steps = round(config.max_travel / config.step_length)
        self._motion = ExitStack()
        self._motion.enter_context(sim.in_motion())
        self._closed = False
        try:
            self._lo, self._hi = contact_limits(sim, block)
            self.frame, start = pre_contact(sim, block, float(np.clip(w, self._lo, self._hi)), config)
            sim.teleport_finger(start)
            self.target = self.frame.to_frame(start)
            self._start_x = self.target[0]
            if any(dist < 0 for dist in _tip_distances(sim)):
                sim.teleport_finger(np.asarray(sim.finger.park))
                self.end = PushEnd.NO_ACCESS
            elif self._max_steps <= 0:
                self.end = PushEnd.MAX_DISTANCE
            self.state = observe(sim, block, self.frame)
            self._p0 = float(self.state[StateIndex.P])
        except BaseException:
            self._leave()
            raise

    def __enter__(self) -> SteppedPush:
        return self

    def __exit__(self, *exc: object) -> None:
        self._leave()

    def observation(self) -> PushObservation:
        """What a policy sees before the next step."""
        return PushObservation(
            self.block,
            len(self.samples),
            self.state,
            float(self.target[0] - self._start_x),
            float(self.state[StateIndex.Q_X]),
        )

    def step(self, action: np.ndarray) -> PushEnd | None:
        """Apply ``action`` ``(phi, w, v)`` (3,): retract (``v >= 0.5``), or advance 1 mm along heading
        ``phi`` (clipped to ``config.max_heading``) while sliding the contact location towards ``w``
        (clipped to :func:`contact_limits`) and record a sample. Returns how the push ended (then
        call :meth:`finish`), or None while it goes on."""
        if self.end is not None or self._closed:
            raise RuntimeError(f"the push of {self.block} has ended ({self.end}); begin a new one")
        action = _as_action(action, "step given")
        if action[ActionIndex.V] >= RETRACT_THRESHOLD:
            self.end = PushEnd.RETRACT
            return self.end
        sim, cfg = self.sim, self.config
        action = np.array(
            [np.clip(action[0], -cfg.max_heading, cfg.max_heading), np.clip(action[1], self._lo, self._hi), 0.0]
        )
        new_target = _next_target(self.target, action, cfg)
        tripped, step_peak = _advance(sim, self.frame, self.target, new_target, cfg)
        self.peak = max(self.peak, step_peak)
        self.target = new_target
        next_state = observe(sim, self.block, self.frame)
        self.samples.append(
            Sample(
                step=len(self.samples),
                state=self.state,
                action=action,
                next_state=next_state,
                block_pose=sim.block_pose(self.block).planar(),
                finger_position=sim.finger_position(),
                wrist_force=sim.finger_force(),
                time=sim.time,
            )
        )
        self.state = next_state
        if tripped:
            self.end = PushEnd.FORCE_LIMIT
        elif self._extractable(next_state):
            self.end = PushEnd.EXTRACTABLE
        elif perturbation_tripped(cfg, self._p0, float(next_state[StateIndex.P])):
            self.end = PushEnd.PERTURBATION
        elif self.goal_displacement is not None and next_state[StateIndex.Q_X] >= self.goal_displacement:
            self.end = PushEnd.GOAL
        elif len(self.samples) >= self._max_steps:
            self.end = PushEnd.MAX_DISTANCE
        return self.end

    def _extractable(self, state: np.ndarray) -> bool:
        if self.extract_displacement is None or state[StateIndex.Q_X] < self.extract_displacement:
            return False
        return self.min_protrusion is None or protrusion(self.sim, self.block) >= self.min_protrusion

    def finish(self) -> PushRecord:
        """Back the finger off and park it (unless the push had no access), leave ``in_motion``,
        and return the push's record. Finishing before the push has ended counts as a retract."""
        if self._closed:
            raise RuntimeError(f"the push of {self.block} is already over")
        if self.end != PushEnd.NO_ACCESS:
            _retract(self.sim, self.frame, self.target, self.config)
        record = self._record()
        self._leave()
        return record

    def abandon(self) -> PushRecord:
        """Leave ``in_motion`` without moving anything (the finger stays where it is) and return the
        record so far; a push that has not ended counts as a retract."""
        if self._closed:
            raise RuntimeError(f"the push of {self.block} is already over")
        self._leave()
        return self._record()

    def _record(self) -> PushRecord:
        end = self.end or PushEnd.RETRACT
        if end == PushEnd.NO_ACCESS:
            return PushRecord(self.block.layer, int(self.block.position), end, (), 0.0, 0.0, 0.0)
        return PushRecord(
            layer=self.block.layer,
            position=int(self.block.position),
            end=end,
            samples=tuple(self.samples),
            displacement=float(self.state[StateIndex.Q_X]),
            max_force=self.peak,
            perturbation=self.sim.tower_perturbation(exclude=self.block),
        )

    def _leave(self) -> None:
        self._closed = True
        self._motion.close()


def _check_block(sim: TowerSim, block: BlockId) -> None:
    if not 0 <= block.layer < sim.spec.layers:
        raise ValueError(f"no block {block} in a tower of {sim.spec.layers} layers")


def _as_action(action: np.ndarray, source: str) -> np.ndarray:
    """``action`` as a float array (3,); a ValueError naming ``source`` if it is not finite."""
    action = np.asarray(action, dtype=float).reshape(ACTION_DIM)
    if not np.all(np.isfinite(action)):
        raise ValueError(f"{source} a non-finite action {action!r}")
    return action


def _next_target(target: np.ndarray, action: np.ndarray, config: PushConfig) -> np.ndarray:
    """The finger's next target (push frame): 1 mm along heading ``phi``, its contact
    location sliding towards ``w`` by at most ``max_lateral_rate``."""
    phi, w = float(action[0]), float(action[1])
    new = target.copy()
    new[0] += config.step_length * np.cos(phi)
    lateral_goal = w + config.step_length * np.sin(phi)
    new[1] += np.clip(lateral_goal - target[1], -config.max_lateral_rate, config.max_lateral_rate)
    return new


def _advance(
    sim: TowerSim, frame: PushFrame, old: np.ndarray, new: np.ndarray, config: PushConfig
) -> tuple[bool, float]:
    """Drive the finger's target from ``old`` to ``new`` at ``config.speed``, then wait
    ``config.settle_time``. Returns whether the force limit tripped and the peak in-plane force."""
    dt = sim.physics.timestep
    n_move = max(1, round(float(np.linalg.norm(new - old)) / config.speed / dt))
    n_total = n_move + round(config.settle_time / dt)
    limit2 = config.force_limit**2
    peak2 = 0.0
    for k in range(1, n_total + 1):
        a = min(1.0, k / n_move)
        sim.set_finger_target(frame.to_world(old + a * (new - old)))
        sim.step()
        if k % config.force_check_every == 0:
            fx, fy, _ = sim.finger_force()
            f2 = fx * fx + fy * fy
            peak2 = max(peak2, f2)
            if f2 > limit2:
                return True, float(np.sqrt(peak2))
    return False, float(np.sqrt(peak2))


def _tip_distances(sim: TowerSim) -> list[float]:
    tip = sim.model.geom("fingertip_geom").id
    return [
        float(sim.data.contact[i].dist)
        for i in range(sim.data.ncon)
        if tip in (sim.data.contact[i].geom1, sim.data.contact[i].geom2)
    ]


def _retract(sim: TowerSim, frame: PushFrame, target_local: np.ndarray, config: PushConfig) -> None:
    """Back the finger off along the push axis, then return it to its park position."""
    dt = sim.physics.timestep
    n = max(1, round(config.retract_time / dt))
    back = target_local.copy()
    back[0] -= config.retract_distance
    for k in range(1, n + 1):
        a = k / n
        sim.set_finger_target(frame.to_world(target_local + a * (back - target_local)))
        sim.step()
    sim.teleport_finger(np.asarray(sim.finger.park))
