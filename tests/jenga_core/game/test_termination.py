from __future__ import annotations

import numpy as np

from jenga_core.game.termination import Termination, TerminationConfig, check, dropped_blocks, toppled
from jenga_core.sim.blocks import BlockId, Position
from tests.conftest import SettledTower

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def test_a_standing_tower_has_not_terminated(tower: SettledTower) -> None:
    assert check(tower.fresh(), TerminationConfig()) is None


def test_a_block_on_the_table_beside_the_tower_is_dropped(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = BlockId(6, Position.LEFT)
    sim.teleport_block(block, np.array([0.12, 0.0, 0.0075]), IDENTITY)
    config = TerminationConfig()
    assert dropped_blocks(sim, config) == [block.index]
    assert dropped_blocks(sim, config, held=block.index) == []
    assert check(sim, config) == Termination.BLOCK_DROPPED


def test_a_block_pushed_out_but_resting_is_not_dropped(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = BlockId(6, Position.MIDDLE)
    pose = sim.block_pose(block)
    sim.teleport_block(block, pose.position + np.array([0.0, 0.04, 0.0]), pose.quaternion)
    assert dropped_blocks(sim, TerminationConfig()) == []


def test_four_blocks_scattered_is_a_toppled_tower(tower: SettledTower) -> None:
    sim = tower.fresh()
    config = TerminationConfig()
    for i, layer in enumerate((14, 15, 16)):
        sim.teleport_block(BlockId(layer, Position.LEFT), np.array([0.2, 0.05 * i, 0.0075]), IDENTITY)
    assert not toppled(sim, config), "three fallen blocks are not yet a toppled tower"
    sim.teleport_block(BlockId(17, Position.LEFT), np.array([0.2, 0.2, 0.0075]), IDENTITY)
    assert toppled(sim, config)
    assert check(sim, config) == Termination.TOWER_TOPPLED
