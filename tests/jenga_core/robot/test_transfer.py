"""Free-space transfers: the planned path keeps out of the tower's reach, and on the emulated rig the
fingertip touches no block on the way."""

from __future__ import annotations

import numpy as np
import pytest

from jenga_core.game.play import PlayConfig
from jenga_core.primitives.push import ConstantPush, PushConfig
from jenga_core.primitives.records import PushEnd
from jenga_core.robot.emulated import EmulatedRig
from jenga_core.robot.player import RobotPlayer
from jenga_core.robot.tower_watch import TruthWatch
from jenga_core.robot.transfer import TransferConfig, keep_out_radius, plan_transfer
from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.tower import TowerSim

R = 0.1
CONFIG = TransferConfig()


def _radii(points: np.ndarray) -> np.ndarray:
    return np.hypot(points[:, 0], points[:, 1])


def test_a_transfer_goes_out_around_and_in_within_the_speed_limit() -> None:
    start = np.array([-0.02, 0.005, 0.03])  # mid-push, inside the tower's reach, pushing along +x
    goal = np.array([0.006, -0.047, 0.2])  # the next pre-contact pose, pushing along +y, higher up
    path = plan_transfer(
        start, goal, R, CONFIG, exit_direction=np.array([-1.0, 0, 0]), entry_direction=np.array([0, 1.0, 0])
    )
    targets, k = path.targets, path.approach_start
    np.testing.assert_allclose(targets[-1], goal)
    assert 0 < k < len(targets)
    out_and_around, approach = targets[:k], targets[k:]
    inside = _radii(out_and_around) < R - 1e-9
    # the way out: straight back along -x at the start's y and z, until the keep-out circle
    np.testing.assert_allclose(out_and_around[inside][:, 1:], np.tile(start[1:], (int(inside.sum()), 1)))
    assert np.all(np.diff(out_and_around[inside][:, 0]) < 0)
    first_out = int(np.argmin(inside))
    assert np.all(_radii(out_and_around[first_out:]) >= R - 1e-9), "around the tower outside the circle"
    # the way in: along +y at the goal's x and z
    np.testing.assert_allclose(approach[:, [0, 2]], np.tile(goal[[0, 2]], (len(approach), 1)), atol=1e-12)
    assert np.all(np.diff(approach[:, 1]) >= 0)
    steps = np.linalg.norm(np.diff(np.vstack([start, targets]), axis=0), axis=1)
    speeds = steps / path.durations
    assert speeds.max() <= CONFIG.speed * (1 + 1e-9)
    slow = np.linalg.norm(targets - goal, axis=1) < CONFIG.slow_distance - 1e-6
    assert slow.any() and speeds[slow].max() <= CONFIG.approach_speed * (1 + 1e-9), "slow next to the tower"
    assert path.duration == pytest.approx(path.durations.sum()) and path.length > 0.1


def test_a_transfer_from_far_out_comes_to_the_circle_first() -> None:
    park = np.array([0.0, -0.25, 0.05])
    goal = np.array([-0.046, 0.0, 0.02])
    path = plan_transfer(park, goal, R, CONFIG, entry_direction=np.array([1.0, 0, 0]))
    around = path.targets[: path.approach_start]
    assert np.all(_radii(around) >= R - 1e-9)
    # in radially, then a quarter circle: not a spiral from 0.25 m
    assert path.length < (0.25 - R) + R * np.pi / 2 + (R - 0.046) + 0.01
    back = plan_transfer(goal, park, R, CONFIG, exit_direction=np.array([-1.0, 0, 0]))
    assert back.approach_start == len(back.targets), "no guarded leg on the way to park"
    np.testing.assert_allclose(back.targets[-1], park)


def test_a_transfer_needs_its_ways_out_and_in() -> None:
    with pytest.raises(ValueError, match="give its way out"):
        plan_transfer(np.zeros(3), np.array([0.3, 0, 0.1]), R, CONFIG)
    with pytest.raises(ValueError, match="give its way in"):
        plan_transfer(np.array([0.3, 0, 0.1]), np.zeros(3), R, CONFIG)
    with pytest.raises(ValueError, match="approach_speed"):
        TransferConfig(speed=0.1, approach_speed=0.2)


def test_the_keep_out_radius_covers_a_block_pushed_all_the_way() -> None:
    spec = TowerSpec.sample(0)
    push = PushConfig()
    radius = keep_out_radius(spec, push, 0.004, 0.0)
    length = max(b.length for b in spec.blocks)
    # the far corner of an outer block pushed out by the whole travel
    corner = np.hypot(length / 2 + push.max_travel, 1.5 * length / 3)
    assert radius >= corner + 0.004


def test_transfers_round_a_settled_tower_touch_no_block(rig: EmulatedRig) -> None:
    sim = rig.sim
    touched: list[tuple[float, int]] = []

    def watch(s: TowerSim) -> None:
        touched.extend((s.time, block) for block, _, _ in s.finger_contacts())

    player = RobotPlayer(rig)
    start = rig.truth(segmentation=False)
    unwatch = sim.watch(watch)
    try:
        stops = [BlockId(2, Position.MIDDLE), BlockId(11, Position.LEFT)]  # both push axes, low and high
        for block in stops:
            frame = player.estimator.slot_frame(block)
            slot, dims = player.estimator.slot(block), sim.spec.block(block)
            reach = dims.length / 2 + sim.finger.radius + PushConfig().standoff
            goal = frame.to_world(np.array([-reach, 0.0, slot.position[2]]))
            result = player.transfer_to(goal, entry_direction=frame.axis)
            assert not result.blocked
            assert np.linalg.norm(rig.truth(segmentation=False).finger_position - goal) < 1e-3
        player.park()
    finally:
        unwatch()
    assert touched == [], f"the fingertip touched blocks {sorted({b for _, b in touched})}"
    assert len(player.transfers) == 4  # in, in (out along the first axis on the way), back out, park
    moved = TruthWatch(sim.spec, start).displacements(rig.truth(segmentation=False))
    # the settled tower creeps by 0.15 mm over these seconds untouched (measured with the probe parked)
    assert moved.max() < 3e-4, "no block was moved"
    np.testing.assert_allclose(rig.truth(segmentation=False).finger_position, sim.finger.park, atol=1e-3)


def test_a_blocked_approach_is_felt_and_the_push_refused(rig: EmulatedRig) -> None:
    sim = rig.sim
    block = BlockId(5, Position.MIDDLE)
    pose = sim.block_pose(block)
    axis = np.array([np.cos(pose.yaw), np.sin(pose.yaw), 0.0])
    sim.teleport_block(block, pose.position - 0.012 * axis, pose.quaternion)  # into the approach path
    player = RobotPlayer(rig, PlayConfig(push=PushConfig(max_travel=0.01)))
    pushed = player.push(block, ConstantPush())
    assert pushed.record.end == PushEnd.NO_ACCESS and pushed.record.samples == ()
    assert pushed.transfer is not None and pushed.transfer.blocked
    assert np.hypot(*player.here[:2]) >= player.radius - 1e-9, "it backed out of the tower's reach"
