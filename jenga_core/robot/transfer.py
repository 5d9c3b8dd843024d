"""Free-space transfer moves of the fingertip between pushes: out, around the tower, and in.

The sim session teleports its probe from one push to the next; a robot cannot. A transfer here
is a path of fingertip targets, sent to a driver as short :class:`~jenga_core.robot.interface.Motion`\\ s
under a speed limit, that never comes near a block:

1. **out**: from where the last push left the fingertip, straight back along that push's axis
   (the way it came in) until it is outside the *keep-out circle* around the tower's axis;
2. **around**: from there to the entry point of the next push: radially in to the keep-out circle
   (from a pose farther out, such as the park pose), round the circle the shorter way while the
   height changes, and radially out (to a goal farther out); every point stays at least the
   keep-out radius from the tower's axis;
3. **in**: straight along the next push's axis to its pre-contact pose, the last
   ``slow_distance`` at ``approach_speed``, then a short hold for the servo to settle.

The keep-out radius (:func:`keep_out_radius`) is the half-diagonal of the tower's footprint plus
the farthest a push can move a block out (its ``max_travel``), the fingertip's radius and
``margin``: blocks pushed out of earlier pushes stay inside it. The tower stands at the world
origin (the interface's frame), z up. Waypoints are at most ``speed * motion_period`` apart, each
one motion of ``motion_period`` (or the distance at ``approach_speed`` near the tower).

A guarded move: during the *in* leg, a filtered force above ``contact_force`` means the approach
is blocked (the tower has shifted into it): :func:`run_transfer` stops there and reports it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from jenga_core.primitives.push import PushConfig
from jenga_core.robot.interface import Motion, Robot, RobotObservation
from jenga_core.sim.blocks import TowerSpec

ON_CIRCLE = 1e-9
"""Metres within which a point counts as on the keep-out circle (rounding of :func:`exit_point`)."""
_NO_ARC = 1e-9
"""Metres under which the way round the keep-out circle is no way at all (no points)."""


@dataclass(frozen=True)
class TransferConfig:
    """How the fingertip moves through free space (SI units)."""

    speed: float = 0.25
    """Speed limit of the fingertip away from the tower, m/s (an ABB IRB 120 reaches 6.2 m/s;
    a quarter of a metre a second keeps a transfer under two seconds)."""
    approach_speed: float = 0.05
    """Speed over the last ``slow_distance`` before a pre-contact pose and the first after a push, m/s."""
    slow_distance: float = 0.01
    """Length of the slow legs next to the tower, metres."""
    motion_period: float = 0.004
    """Duration of one transfer motion, s (two 2 ms control periods of the emulated rig)."""
    margin: float = 0.015
    """Clearance kept beyond the farthest reach of any block, metres."""
    settle_time: float = 0.03
    """Hold at the end of a transfer for the servo to settle, s."""
    contact_force: float = 0.15
    """In-plane filtered force (N) that means contact during the approach: ten times the filtered
    noise of the emulated rig's sensor (0.05 N white through 5 Hz is about 0.01 N)."""

    def __post_init__(self) -> None:
        for name in ("speed", "approach_speed", "motion_period", "contact_force"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"TransferConfig.{name} must be > 0, got {value}")
        for name in ("slow_distance", "margin", "settle_time"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"TransferConfig.{name} must be >= 0, got {value}")
        if self.approach_speed > self.speed:
            raise ValueError(
                f"TransferConfig.approach_speed ({self.approach_speed} m/s) must not exceed speed ({self.speed} m/s)"
            )


def keep_out_radius(spec: TowerSpec, push: PushConfig, finger_radius: float, margin: float) -> float:
    """Radius (metres) about the tower's axis that no block reaches, fingertip included: the
    footprint's half-diagonal plus a push's ``max_travel`` (a block pushed out by it), the
    fingertip's radius and ``margin``."""
    length = max(b.length for b in spec.blocks)
    return float(np.sqrt(2.0) * length / 2 + push.max_travel + finger_radius + margin)


@dataclass(frozen=True, eq=False)
class TransferPath:
    """A transfer as fingertip targets: ``targets`` (n, 3) metres world frame and ``durations``
    (n,) seconds (one motion each), and ``approach_start`` the index of the first target of the
    guarded *in* leg (n when there is none). ``length`` metres, ``duration`` seconds."""

    targets: np.ndarray
    durations: np.ndarray
    approach_start: int

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.targets, axis=0), axis=1).sum()) if len(self.targets) > 1 else 0.0

    @property
    def duration(self) -> float:
        return float(self.durations.sum())

    def motions(self) -> list[Motion]:
        return [Motion(t, float(d)) for t, d in zip(self.targets, self.durations, strict=True)]


def _radial(point: np.ndarray) -> float:
    return float(np.hypot(point[0], point[1]))


def outside(point: np.ndarray, radius: float) -> bool:
    """Whether ``point`` (3,) lies on or outside the circle of ``radius`` about the tower's axis."""
    return _radial(point) >= radius - ON_CIRCLE


def exit_point(start: np.ndarray, direction: np.ndarray, radius: float) -> np.ndarray:
    """The first point (3,) along ``start + s * direction`` (s >= 0, ``direction`` horizontal) at
    ``radius`` or more from the tower's axis: ``start`` itself when it is outside already."""
    p, d = np.asarray(start, dtype=float), np.asarray(direction, dtype=float)
    d = np.array([d[0], d[1], 0.0]) / np.hypot(d[0], d[1])
    if outside(p, radius):
        return p.copy()
    # |p_xy + s d_xy|^2 = r^2, the positive root
    b = float(p[:2] @ d[:2])
    c = float(p[:2] @ p[:2]) - radius**2
    s = -b + np.sqrt(b * b - c)
    return p + s * d


def _line(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Points from ``a`` (excluded) to ``b`` (included), at most ``step`` apart: (k, 3)."""
    n = max(1, int(np.ceil(np.linalg.norm(b - a) / step - 1e-9)))
    s = np.arange(1, n + 1)[:, None] / n
    return a + s * (b - a)


def _around(a: np.ndarray, b: np.ndarray, radius: float, step: float) -> np.ndarray:
    """Points from ``a`` (excluded) to ``b`` (included), both at least ``radius`` from the z axis, at
    most about ``step`` apart (k, 3): radially in from ``a`` to the circle of ``radius`` (when
    outside it), round that circle the shorter way while the height changes to ``b``'s, and radially
    out to ``b``. Every point keeps at least ``radius`` from the axis."""
    ta, tb = float(np.arctan2(a[1], a[0])), float(np.arctan2(b[1], b[0]))
    dt = (tb - ta + np.pi) % (2 * np.pi) - np.pi
    on_a = np.array([radius * np.cos(ta), radius * np.sin(ta), a[2]])
    on_b = np.array([radius * np.cos(tb), radius * np.sin(tb), b[2]])
    parts = []
    if np.linalg.norm(on_a - a) > ON_CIRCLE:
        parts.append(_line(a, on_a, step))
    length = float(np.hypot(radius * abs(dt), b[2] - a[2]))
    if length > _NO_ARC:
        n = max(1, int(np.ceil(length / step - 1e-9)))
        s = np.arange(1, n + 1) / n
        t, z = ta + s * dt, a[2] + s * (b[2] - a[2])
        parts.append(np.stack([radius * np.cos(t), radius * np.sin(t), z], axis=1))
    if np.linalg.norm(b - on_b) > ON_CIRCLE:
        parts.append(_line(on_b, b, step))
    if not parts:
        return np.zeros((0, 3))
    out = np.vstack(parts)
    out[-1] = b
    return out


def _horizontal(direction: np.ndarray) -> np.ndarray:
    d = np.asarray(direction, dtype=float)
    return np.array([d[0], d[1], 0.0]) / np.hypot(d[0], d[1])


def _straight(a: np.ndarray, b: np.ndarray, slow_at_a: bool, config: TransferConfig) -> list[tuple[np.ndarray, float]]:
    """The legs (points, seconds a point) of a straight move from ``a`` to ``b``: its first (or, with
    ``slow_at_a`` False, its last) ``slow_distance`` at ``approach_speed``, the rest at ``speed``."""
    fast, slow = config.speed * config.motion_period, config.approach_speed * config.motion_period
    length = float(np.linalg.norm(b - a))
    if length == 0:
        return []
    cut = min(config.slow_distance, length) / length
    mid = a + cut * (b - a) if slow_at_a else b - cut * (b - a)
    legs = [(a, mid, slow), (mid, b, fast)] if slow_at_a else [(a, mid, fast), (mid, b, slow)]
    out = []
    for p, q, step in legs:
        if np.linalg.norm(q - p) > 0:
            out.append((_line(p, q, step), config.motion_period))
    return out


def plan_transfer(
    start: np.ndarray,
    goal: np.ndarray,
    radius: float,
    config: TransferConfig,
    *,
    exit_direction: np.ndarray | None = None,
    entry_direction: np.ndarray | None = None,
) -> TransferPath:
    """The transfer from ``start`` (3,) to ``goal`` (3,) (world frame, metres) about a tower whose
    blocks all lie within ``radius`` of its axis.

    ``exit_direction`` (3,): the way out from ``start`` (minus the last push's axis), needed when
    ``start`` is inside the keep-out circle; ``entry_direction`` (3,): the way in to ``goal`` (the
    next push's axis), needed when ``goal`` is inside it. Without an entry direction the goal must
    lie outside the circle (a park pose); the path then has no guarded leg.
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    legs: list[tuple[np.ndarray, float]] = []  # (points, seconds a point)
    here = start
    if not outside(start, radius):
        if exit_direction is None:
            raise ValueError(f"the start {start.tolist()} is inside the keep-out radius {radius} m: give its way out")
        here = exit_point(start, _horizontal(exit_direction), radius)
        legs += _straight(start, here, True, config)
    inside = not outside(goal, radius)
    if inside and entry_direction is None:
        raise ValueError(f"the goal {goal.tolist()} is inside the keep-out radius {radius} m: give its way in")
    entry = exit_point(goal, -_horizontal(entry_direction), radius) if inside and entry_direction is not None else goal
    if np.linalg.norm(entry - here) > 0:
        legs.append((_around(here, entry, radius, config.speed * config.motion_period), config.motion_period))
    approach_start = sum(len(p) for p, _ in legs)
    if inside:
        legs += _straight(entry, goal, False, config)
    if config.settle_time > 0:
        legs.append((goal[None, :], config.settle_time))
    if not legs:
        return TransferPath(np.zeros((0, 3)), np.zeros(0), 0)
    targets = np.vstack([p for p, _ in legs])
    durations = np.concatenate([np.full(len(p), dt) for p, dt in legs])
    return TransferPath(targets, durations, min(approach_start, len(targets)) if inside else len(targets))


@dataclass(frozen=True)
class TransferResult:
    """How a transfer went: ``blocked`` when the guarded approach felt contact (the fingertip then
    stopped at ``stopped_at``, world frame, metres; else the goal); ``motions`` sent; ``seconds``
    of robot time it took (its observations' clock)."""

    blocked: bool
    stopped_at: np.ndarray
    motions: int
    seconds: float


def run_transfer(
    robot: Robot,
    path: TransferPath,
    config: TransferConfig,
    *,
    seen: Callable[[RobotObservation], None] | None = None,
) -> TransferResult:
    """Send ``path``'s motions to ``robot`` one by one. On the guarded leg (from
    ``path.approach_start``) each motion is followed by a force reading (``observe(image=False)``);
    an in-plane force above ``config.contact_force`` stops the transfer there (``blocked``).
    ``seen`` is told every reading. An :class:`~jenga_core.robot.interface.EmergencyStop` raised
    by the robot propagates."""
    t0 = robot.observe(image=False).time
    sent = 0
    for k, motion in enumerate(path.motions()):
        robot.send(motion)
        sent += 1
        if k >= path.approach_start:
            reading = robot.observe(image=False)
            if seen is not None:
                seen(reading)
            if float(np.hypot(reading.force[0], reading.force[1])) > config.contact_force:
                return TransferResult(True, motion.target.copy(), sent, reading.time - t0)
    end = robot.observe(image=False)
    stopped = path.targets[-1].copy() if len(path.targets) else end.finger_position.copy()
    return TransferResult(False, stopped, sent, end.time - t0)
