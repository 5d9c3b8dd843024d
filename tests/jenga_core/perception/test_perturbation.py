"""The tower perturbation from the rig camera against the simulation's truth."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from jenga_core.perception.camera import Camera
from jenga_core.perception.layout import tower_height
from jenga_core.perception.perturbation import PerturbationConfig, PerturbationEstimator, top_slot_pose
from jenga_core.primitives.push import SteppedPush
from jenga_core.robot.emulated import render_rgb
from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.tower import TowerSim
from tests.conftest import SettledTower


@dataclass
class Rig:
    sim: TowerSim
    renderer: mujoco.Renderer
    camera: Camera
    reference: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray

    def frame(self) -> np.ndarray:
        return render_rgb(self.renderer, self.sim)

    def estimator(self) -> PerturbationEstimator:
        return PerturbationEstimator(self.camera, self.sim.spec, self.reference)

    def move_tower(self, shift: np.ndarray, yaw: float = 0.0) -> None:
        """Teleport every block: the whole tower turned by ``yaw`` about its axis, then shifted."""
        centre = np.array([*self.positions[:, :2].mean(axis=0), 0.0])
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        turn = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        for i in range(self.sim.n_blocks):
            q = np.empty(4)
            mujoco.mju_mulQuat(q, turn, self.quaternions[i])
            position = (self.positions[i] - centre) @ rot.T + centre + shift
            self.sim.teleport_block(BlockId.from_index(i), position, q)
        mujoco.mj_forward(self.sim.model, self.sim.data)


@pytest.fixture
def rig(tower: SettledTower) -> Iterator[Rig]:
    sim = tower.sim
    renderer = mujoco.Renderer(sim.model, height=480, width=640)
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    try:
        yield Rig(
            sim,
            renderer,
            Camera.from_sim(sim),
            render_rgb(renderer, sim),
            sim.block_positions().copy(),
            sim.block_quaternions().copy(),
        )
    finally:
        renderer.close()


def test_a_still_tower_with_the_fingertip_in_view_is_unperturbed(rig: Rig) -> None:
    """The fingertip moved in front of the tower (an occluder), the tower left alone for 0.2 s."""
    sim = rig.sim
    estimator = rig.estimator()
    view = -rig.camera.rotation[:, 2]
    target = np.array([0.0, 0.0, 0.12]) - 0.08 * view / np.linalg.norm(view)
    sim.set_finger_target(target)
    sim.step_for(0.2)
    assert np.linalg.norm(sim.finger_position() - target) < 0.01  # it is there, in front of the tower
    truth = sim.tower_perturbation()
    frame = rig.frame()
    est = estimator.estimate(frame, fingertip=(sim.finger_position(), sim.finger.radius))
    assert truth < 2e-5
    assert est.p < 2e-5  # 20 micrometres; the calibration pushes' truth reaches tenths of a millimetre
    assert np.isfinite(est.displacement).sum() >= sim.n_blocks - 3
    # not told where the fingertip is, the blocks it hides still read as nearly still
    assert estimator.estimate(frame).p < 2e-4


@pytest.mark.parametrize(
    ("shift_mm", "yaw_deg"),
    [((2.0, 0.0, 0.0), 0.0), ((0.0, 5.0, 0.0), 0.0), ((-7.0, 7.0, 0.0), 0.0), ((0.0, 0.0, 0.0), 2.0)],
)
def test_a_rigidly_moved_tower_gives_its_displacement(
    rig: Rig, shift_mm: tuple[float, float, float], yaw_deg: float
) -> None:
    estimator = rig.estimator()
    pushed = BlockId(6, Position.MIDDLE)
    rig.move_tower(np.array(shift_mm) * 1e-3, np.radians(yaw_deg))
    truth = rig.sim.tower_perturbation(exclude=pushed)
    est = estimator.estimate(rig.frame(), exclude=pushed)
    assert truth > 5e-4
    assert est.p == pytest.approx(truth, rel=0.15)
    assert np.isnan(est.displacement[pushed.index])


def test_the_pushed_blocks_own_motion_does_not_count(rig: Rig, tower: SettledTower) -> None:
    """A loose block pushed 12 mm out for real: left out, the tower reads as (nearly) still."""
    sim = rig.sim
    block = tower.loose_block(max_layer=8)
    estimator = rig.estimator()
    start = sim.block_pose(block).position.copy()
    with SteppedPush(sim, block, 0.0) as stepped:
        while stepped.end is None and np.linalg.norm(sim.block_pose(block).position - start) < 0.012:
            stepped.step(np.zeros(3))
        stepped.finish()
    assert np.linalg.norm(sim.block_pose(block).position - start) > 0.01
    truth = sim.tower_perturbation(exclude=block)
    frame = rig.frame()
    left_out = estimator.estimate(frame, exclude=block)
    assert truth < 1e-4
    assert left_out.p < truth + 1.5e-4
    assert np.isnan(left_out.motion[block.index]).all()
    counted = rig.estimator().estimate(frame)  # not left out, its motion is seen (shrunk by the prior)
    assert counted.displacement[block.index] > 0.002
    assert counted.p > left_out.p + 3e-5  # one block of 54 at a few millimetres


def test_gone_and_moved_blocks(rig: Rig) -> None:
    """A block taken out is not estimated; one left displaced starts where it was left."""
    estimator = rig.estimator()
    gone, moved = BlockId(4, Position.LEFT), BlockId(7, Position.RIGHT)
    estimator.gone(gone)
    pose = rig.sim.block_pose(moved)
    shift = 0.01 * estimator.slots[moved.index].axis
    rig.sim.teleport_block(moved, pose.position + shift, rig.quaternions[moved.index])
    mujoco.mj_forward(rig.sim.model, rig.sim.data)
    estimator.moved(moved, pose.position + shift, pose.yaw)
    est = estimator.estimate(rig.frame())
    assert np.isnan(est.displacement[gone.index])
    assert est.displacement[moved.index] == pytest.approx(0.01, abs=2e-3)
    others = np.delete(est.displacement, [gone.index, moved.index])
    assert np.nanmean(others) < 2e-4


def test_a_block_laid_on_top_is_referenced_where_it_was_laid(rig: Rig, tower: SettledTower) -> None:
    sim = rig.sim
    block = tower.loose_block(max_layer=8)
    estimator = rig.estimator()
    estimator.gone(block)
    laid, yaw = top_slot_pose(sim.spec, block, (sim.spec.layers, int(Position.MIDDLE)))
    assert laid == pytest.approx([0.0, 0.0, tower_height(sim.spec) + sim.spec.block(block).height / 2])
    assert yaw == (0.0 if sim.spec.layers % 2 == 0 else pytest.approx(np.pi / 2))
    quat = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    sim.teleport_block(block, laid, quat)
    mujoco.mj_forward(sim.model, sim.data)
    estimator.placed(block, rig.frame(), laid, yaw)
    shift = np.array([0.002, -0.001, 0.0])
    sim.teleport_block(block, laid + shift, quat)
    mujoco.mj_forward(sim.model, sim.data)
    est = estimator.estimate(rig.frame())
    assert est.displacement[block.index] == pytest.approx(np.linalg.norm(shift), abs=1e-3)
    # the knocked block now covers part of the top layer's faces, which costs a little
    assert np.nanmean(np.delete(est.displacement, block.index)) < 2.5e-4


def test_a_block_laid_out_of_sight_is_not_estimated_and_breaks_nothing(rig: Rig, tower: SettledTower) -> None:
    """A block laid where none of its pixels show (behind the others, or out of the frame) has no
    template: it is left out of the estimate (a robot game once crashed on it)."""
    block = tower.loose_block(max_layer=8)
    estimator = rig.estimator()
    estimator.gone(block)
    estimator.placed(block, rig.frame(), np.array([0.6, 0.6, 0.05]), 0.0)  # far outside the tower's image
    est = estimator.estimate(rig.frame())
    assert np.isnan(est.displacement[block.index])
    assert np.isfinite(est.p) and est.p < 2e-4


def test_bad_input_is_refused(rig: Rig) -> None:
    estimator = rig.estimator()
    with pytest.raises(ValueError, match=r"\(480, 640, 3\) RGB"):
        estimator.estimate(np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        estimator.estimate(rig.reference.astype(np.float32))
    with pytest.raises(ValueError, match="no block"):
        estimator.estimate(rig.reference, exclude=BlockId(40, Position.MIDDLE))
    with pytest.raises(ValueError, match=r"\(480, 640, 3\) RGB"):
        PerturbationEstimator(rig.camera, rig.sim.spec, rig.reference[:, :, :2])
    with pytest.raises(ValueError, match="one iteration count per level"):
        PerturbationConfig(levels=(0.5, 1.0), iterations=(3,))
    with pytest.raises(ValueError, match="prior_along_view_sd"):
        PerturbationConfig(prior_along_view_sd=0.0)
    with pytest.raises(ValueError, match="not a top slot"):
        top_slot_pose(rig.sim.spec, BlockId(3, Position.LEFT), (2, 1))
