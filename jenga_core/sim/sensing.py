"""What the robot senses, with or without noise: a layer over the ground truth of the sim.

The simulated robot of the paper observes its own pose, the blocks' poses and the wrist
force directly (:class:`Observation` from :func:`ground_truth`). A robot session sees noisy
estimates instead: :class:`NoisySensors` adds white force noise and passes it through a
first-order low-pass filter (as a real F/T sensor's output is filtered), and adds Gaussian
noise to the poses the camera would report. The noise layer never touches the physics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jenga_core.sim.tower import TowerSim


@dataclass(frozen=True)
class Observation:
    """One reading of the rig, world frame, SI units.

    ``block_positions`` (n_blocks, 3) metres; ``block_yaws`` (n_blocks,) radians;
    ``finger_position`` (3,) metres (the robot's pose); ``force`` (3,) newtons, the force the
    probe applies; ``time`` seconds.
    """

    block_positions: np.ndarray
    block_yaws: np.ndarray
    finger_position: np.ndarray
    force: np.ndarray
    time: float


@dataclass(frozen=True)
class NoiseConfig:
    """Sensor noise (standard deviations, SI units) and the force filter's cut-off."""

    force_sd: float = 0.05
    """White noise on each force component before filtering, newtons."""
    force_cutoff: float = 5.0
    """First-order low-pass filter cut-off, Hz (0 disables the filter)."""
    position_sd: float = 0.0005
    """Block position noise, metres (the camera's estimate)."""
    yaw_sd: float = np.deg2rad(1.0)
    """Block yaw noise, radians."""
    finger_sd: float = 0.0001
    """Robot pose noise, metres (forward kinematics is accurate)."""

    def __post_init__(self) -> None:
        for name in ("force_sd", "force_cutoff", "position_sd", "yaw_sd", "finger_sd"):
            if getattr(self, name) < 0:
                raise ValueError(f"NoiseConfig.{name} must be >= 0, got {getattr(self, name)}")


def _yaws(quats: np.ndarray) -> np.ndarray:
    w, x, y, z = quats.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def ground_truth(sim: TowerSim) -> Observation:
    """The exact state, as the paper's simulated robot observes it."""
    return Observation(
        block_positions=sim.block_positions(),
        block_yaws=_yaws(sim.block_quaternions()),
        finger_position=sim.finger_position(),
        force=sim.finger_force(),
        time=sim.time,
    )


class NoisySensors:
    """Noisy, filtered readings of a sim: call :meth:`read` once per sample.

    The force filter is ``y += alpha * (x - y)`` with ``alpha = dt / (dt + 1 / (2 pi fc))``,
    ``dt`` the time since the previous reading; the first reading starts the filter.
    """

    def __init__(self, sim: TowerSim, config: NoiseConfig, rng: np.random.Generator) -> None:
        self.sim = sim
        self.config = config
        self.rng = rng
        self._force: np.ndarray | None = None
        self._last_time = 0.0

    def reset(self) -> None:
        self._force = None

    def read(self) -> Observation:
        truth = ground_truth(self.sim)
        c = self.config
        raw_force = truth.force + self.rng.normal(0.0, c.force_sd, 3)
        if self._force is None or c.force_cutoff == 0:
            force = raw_force
        else:
            dt = max(truth.time - self._last_time, 1e-9)
            alpha = dt / (dt + 1.0 / (2.0 * np.pi * c.force_cutoff))
            force = self._force + alpha * (raw_force - self._force)
        self._force = force
        self._last_time = truth.time
        n = len(truth.block_yaws)
        return Observation(
            block_positions=truth.block_positions + self.rng.normal(0.0, c.position_sd, (n, 3)),
            block_yaws=truth.block_yaws + self.rng.normal(0.0, c.yaw_sd, n),
            finger_position=truth.finger_position + self.rng.normal(0.0, c.finger_sd, 3),
            force=force,
            time=truth.time,
        )
