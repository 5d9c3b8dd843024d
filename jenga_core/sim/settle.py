"""Letting a simulated tower come to rest between a game's actions.

The paper's game unit monitors the tower between actions: after a push, or after a block is
laid on top, the tower may still sway and blocks may still slide, and what the next action
meets (or whether a block has dropped, or the tower toppled) is only known once it is still.
:func:`settle` steps the simulation until every block is slower than
:attr:`SettleConfig.max_speed`, bounded in time. It steps inside
:meth:`~jenga_core.sim.tower.TowerSim.resting`, so trees that have come to rest sleep and cost
nearly nothing to step, and inside ``in_motion`` (a tower still moving, not a tower left alone).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from jenga_core.sim.tower import TowerSim


@dataclass(frozen=True)
class SettleConfig:
    """When a tower counts as settled (SI units)."""

    max_speed: float = 0.002
    """Every block slower than this, m/s (a block's speed: its centre's speed plus its angular
    speed times the radius of gyration), counts as at rest."""
    min_time: float = 0.05
    """Simulated seconds waited at least: a block just let go is still at rest for a step."""
    max_time: float = 2.0
    """Simulated seconds waited at most: a tower still moving then is left as it is (and the
    game's termination check judges it)."""
    check_every: float = 0.01
    """Simulated seconds between speed checks."""

    def __post_init__(self) -> None:
        for name in ("max_speed", "min_time", "max_time", "check_every"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"SettleConfig.{name} must be a finite number >= 0, got {value}")
        if self.check_every == 0:
            raise ValueError("SettleConfig.check_every must be > 0 s")
        if self.min_time > self.max_time:
            raise ValueError(f"SettleConfig.min_time ({self.min_time} s) exceeds max_time ({self.max_time} s)")


@dataclass(frozen=True)
class Settled:
    """How a settle went: simulated seconds waited, the fastest block's speed at the end (m/s),
    whether every block came under the speed limit within the time, and the wall time (s)."""

    waited: float
    speed: float
    settled: bool
    wall_time: float


def settle(sim: TowerSim, config: SettleConfig | None = None) -> Settled:
    """Step ``sim`` until every block is slower than ``config.max_speed`` (after ``min_time``),
    or ``max_time`` has passed. The fingertip should be parked (it is not moved)."""
    config = config or SettleConfig()
    wall0 = time.perf_counter()
    t0 = sim.time
    dt = sim.physics.timestep
    every = max(1, round(config.check_every / dt))
    with sim.in_motion(), sim.resting():
        sim.step_for(config.min_time)
        speed = float(sim.block_speeds().max())
        while speed >= config.max_speed and sim.time - t0 < config.max_time - 0.5 * dt:
            sim.step(min(every, max(1, round((config.max_time - (sim.time - t0)) / dt))))
            speed = float(sim.block_speeds().max())
    return Settled(
        waited=sim.time - t0,
        speed=speed,
        settled=speed < config.max_speed,
        wall_time=time.perf_counter() - wall0,
    )
