"""The simulation going unstable is caught within the step it happens, says where, and a
restored tower steps on."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pytest

from jenga_core.sim.tower import SimulationUnstable
from tests.conftest import SettledTower


@pytest.mark.parametrize(
    "corrupt",
    [
        lambda d: d.qvel.__setitem__(10, np.nan),  # NaN in the state (MuJoCo alone would reset it silently)
        lambda d: d.qvel.__setitem__(6, 1e4),  # a block shot off at 10 km/s
        lambda d: d.qpos.__setitem__(0, 5.0),  # a block five metres off
    ],
)
def test_instability_is_caught_in_the_step_and_the_restored_tower_goes_on(
    tower: SettledTower, corrupt: Callable[[mujoco.MjData], None]
) -> None:
    sim = tower.fresh()
    rest = sim.snapshot()
    sim.step(5)  # a sound tower steps
    corrupt(sim.data)
    t = sim.time
    with pytest.raises(SimulationUnstable, match=r"unstable at t = .*block_"):
        sim.step(100)
    assert sim.time <= t + 2 * sim.physics.timestep  # caught in the first step or two
    sim.restore(rest)
    sim.step(20)
    assert np.all(np.isfinite(sim.data.qpos))
