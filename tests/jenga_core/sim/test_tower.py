from __future__ import annotations

import mujoco
import numpy as np

from jenga_core.game.movability import LOAD_THRESHOLD, measure_drift
from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.tower import RADIUS_OF_GYRATION, TowerSim
from tests.conftest import SettledTower


def test_tower_is_eighteen_alternating_layers_at_real_scale(tower: SettledTower) -> None:
    sim = tower.sim
    assert sim.n_blocks == 54
    for layer in range(18):
        for pos in Position:
            pose = sim.block_pose(BlockId(layer, pos))
            expected = 0.0 if layer % 2 == 0 else np.pi / 2
            assert abs(abs(pose.yaw) - expected) < 0.03
    top = sim.block_pose(BlockId(17, Position.MIDDLE)).position[2]
    heights = [b.height for b in sim.spec.blocks]
    # 18 layers of ~14.8 mm blocks: the top layer's centre sits 17.5 layers up.
    assert abs(top - 17.5 * np.mean(heights)) < 0.002
    # Side-by-side blocks of a layer sit one width (plus the gap) apart.
    left = sim.block_pose(BlockId(0, Position.LEFT)).position
    mid = sim.block_pose(BlockId(0, Position.MIDDLE)).position
    assert 0.0245 < np.linalg.norm(left - mid) < 0.0256


def test_left_alone_a_tower_stands_for_ten_seconds() -> None:
    sim = TowerSim(TowerSpec.sample(11))
    assert measure_drift(sim, 10.0) < 0.0002


def test_a_contact_deeper_than_physics_allows_is_caught_before_the_solver(tower: SettledTower) -> None:
    """The guard against narrow-phase failures: a contact deeper than ``max_penetration``
    makes the step lift one block of it by micrometres and collide again, and is counted.
    (Here the overlap is real, so it stays; a bogus one vanishes on the second collision.)"""
    sim = tower.fresh()
    block = BlockId(16, Position.LEFT)
    pose = sim.block_pose(block)
    sim.teleport_block(block, pose.position - np.array([0.0, 0.0, 0.005]), pose.quaternion)
    repairs = sim.collision_repairs
    sim.step()
    # A real 5 mm overlap survives every micrometre lift: all three tries are made and counted.
    assert sim.collision_repairs == repairs + 3
    # A tower at rest never trips the guard.
    calm = tower.fresh()
    repairs = calm.collision_repairs
    calm.step(200)
    assert calm.collision_repairs == repairs


def test_loose_blocks_come_from_geometry_and_load(tower: SettledTower) -> None:
    """Where the geometry says a block should be free, the contact solver finds no load."""
    clearance = tower.sim.spec.support_clearance()
    agree = total = 0
    for block in tower.sim.spec.playable_blocks():
        gap = clearance[block.layer, int(block.position)]
        if gap > 0.00005 or gap == 0.0:
            total += 1
            agree += (tower.loads[block.index] < LOAD_THRESHOLD) == (gap > 0.00005)
    assert total > 30
    assert agree / total >= 0.85
    # The bottom layer's loaded blocks carry most of the tower (about 9 N on one block).
    assert tower.loads[:3].max() > 5.0


def test_perturbation_measures_displacement_of_other_blocks(tower: SettledTower) -> None:
    sim = tower.fresh()
    assert sim.tower_perturbation() < 1e-6
    assert sim.tower_tilt() < 1e-4
    moved = BlockId(10, Position.LEFT)
    pose = sim.block_pose(moved)
    turn, quat = np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), 0.1)
    mujoco.mju_mulQuat(quat, turn, pose.quaternion)
    sim.teleport_block(moved, pose.position + np.array([0.003, 0.004, 0.0]), quat)
    expected = np.hypot(0.005, RADIUS_OF_GYRATION * 0.1)
    assert abs(sim.block_displacements()[moved.index] - expected) < 1e-6
    assert abs(sim.tower_perturbation() - expected / 54) < 1e-6
    assert sim.tower_perturbation(exclude=moved) < 1e-6


def test_snapshot_restore_replays_exactly(tower: SettledTower) -> None:
    sim = tower.fresh()
    sim.set_finger_target(np.array([0.0, -0.2, 0.05]))
    sim.step(50)
    first = sim.block_positions()
    sim.restore(tower.rest)
    sim.set_finger_target(np.array([0.0, -0.2, 0.05]))
    sim.step(50)
    np.testing.assert_array_equal(first, sim.block_positions())


def test_parked_probe_reads_no_horizontal_force(tower: SettledTower) -> None:
    sim = tower.fresh()
    sim.step(10)
    force = sim.finger_force()
    assert np.hypot(force[0], force[1]) < 1e-3
    np.testing.assert_allclose(sim.finger_position(), sim.finger.park, atol=1e-4)
