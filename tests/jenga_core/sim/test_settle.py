from __future__ import annotations

import numpy as np
import pytest

from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.settle import SettleConfig, settle
from tests.conftest import SettledTower


def _drop_top_block(tower: SettledTower, height: float = 0.004) -> BlockId:
    """Lift a top-layer block a few millimetres: let go, it falls and the tower rings."""
    sim = tower.fresh()
    block = BlockId(sim.spec.layers - 1, Position.MIDDLE)
    pose = sim.block_pose(block)
    sim.teleport_block(block, pose.position + np.array([0.0, 0.0, height]), pose.quaternion)
    return block


def test_a_disturbed_tower_settles_under_the_speed_limit_and_sleeps_meanwhile(tower: SettledTower) -> None:
    _drop_top_block(tower)
    sim = tower.sim
    config = SettleConfig(max_speed=0.002, min_time=0.05, max_time=2.0)
    t0 = sim.time
    done = settle(sim, config)
    assert done.settled and done.speed < config.max_speed
    assert done.waited == pytest.approx(sim.time - t0)
    assert config.min_time - 1e-9 <= done.waited < config.max_time, "it waited until the tower was still"
    assert float(sim.block_speeds().max()) < config.max_speed
    # on the way out every block is awake again: pushes run on the awake physics
    assert sim.awake_blocks == sim.n_blocks
    with sim.resting():
        sim.step_for(0.2)
        assert sim.awake_blocks < sim.n_blocks, "a resting tower sleeps"
    assert sim.awake_blocks == sim.n_blocks


def test_settling_is_bounded_in_time_and_says_when_the_tower_did_not_come_to_rest(tower: SettledTower) -> None:
    _drop_top_block(tower, height=0.01)
    done = settle(tower.sim, SettleConfig(max_speed=0.002, min_time=0.01, max_time=0.02))
    assert not done.settled, "20 ms after it was let go 1 cm up, the block is still falling"
    assert done.speed > 0.1
    assert done.waited == pytest.approx(0.02, abs=tower.sim.physics.timestep)


def test_sleeping_makes_a_resting_tower_cheap_to_step(tower: SettledTower) -> None:
    sim = tower.fresh()
    start = sim.block_positions()
    with sim.resting():
        sim.step_for(0.5)
        asleep = sim.n_blocks - sim.awake_blocks
    assert asleep == sim.n_blocks, "every block of a tower at rest falls asleep"
    np.testing.assert_allclose(sim.block_positions(), start, atol=2e-4)


def test_settle_config_refuses_nonsense() -> None:
    with pytest.raises(ValueError, match="max_speed"):
        SettleConfig(max_speed=-1.0)
    with pytest.raises(ValueError, match="exceeds"):
        SettleConfig(min_time=3.0, max_time=1.0)
    with pytest.raises(ValueError, match="check_every"):
        SettleConfig(check_every=0.0)
