"""The camera's estimate of a pushed block: a block an earlier push left out of its slot is
tracked from where it was left."""

from __future__ import annotations

import numpy as np

from jenga_core.perception.synthetic import FrameRenderer
from jenga_core.primitives.push import SteppedPush
from jenga_core.robot.estimator import BlockEstimator
from tests.conftest import SettledTower


def test_a_block_pushed_before_is_tracked_from_where_it_was_left(tower: SettledTower) -> None:
    sim = tower.sim
    block = next(b for b in sim.spec.playable_blocks() if b.layer >= 2 and tower.loads[b.index] < 0.001)
    with SteppedPush(sim, block, 0.0) as stepped:  # the earlier push: 16 mm, then backed off
        while stepped.end is None and len(stepped.samples) < 16:
            stepped.step(np.zeros(3))
        stepped.finish()
    with FrameRenderer(sim.model, sim.spec) as renderer:
        frame = renderer.render(sim.data)
    estimator = BlockEstimator(frame.camera, sim.spec)
    aim = estimator.slot_frame(block)
    pose = sim.block_pose(block)
    left = aim.to_frame(pose.position)
    assert left[0] > 0.012  # it is well out of its slot
    estimator.begin_push(block, aim)
    estimator.moved(block, np.array([left[0], left[1], 0.0, pose.yaw - aim.yaw]))  # where the robot saw it
    estimator.begin_push(block, aim)  # the block is pushed again
    q = estimator.see_segmentation(frame.labels - 1)  # labels: block index + 1, 0 for anything else
    assert abs(q[0] - left[0]) < 0.002, (q, left)  # found where it is, not within 2 mm of its slot
