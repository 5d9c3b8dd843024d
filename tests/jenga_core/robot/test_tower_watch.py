"""The camera's topple check (SilhouetteWatch) on a tower that really falls in the physics, and on
one that only has a block pushed out: it agrees with the ground-truth criteria (TruthWatch)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jenga_core.game.termination import Termination
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.segnet import SegNetSegmenter, load_segnet
from jenga_core.robot.emulated import EmulatedRig
from jenga_core.robot.tower_watch import SilhouetteWatch, TruthWatch
from jenga_core.sim.blocks import BlockId, Position

SEGNET = Path(__file__).resolve().parents[3] / "data" / "perception" / "segnet.npz"


@pytest.fixture(scope="module")
def segmenter() -> Segmenter:
    return SegNetSegmenter(load_segnet(SEGNET)[0])


def _watches(rig: EmulatedRig, segmenter: Segmenter) -> tuple[SilhouetteWatch, TruthWatch]:
    start = rig.observe().image
    assert start is not None
    calibration = rig.calibration()
    silhouette = SilhouetteWatch(calibration.camera, calibration.spec, segmenter, start)
    return silhouette, TruthWatch(calibration.spec, rig.truth(segmentation=False))


def _image(rig: EmulatedRig) -> np.ndarray:
    image = rig.observe().image
    assert image is not None
    return image


def test_a_tower_shoved_over_in_the_physics_is_seen_toppled(rig: EmulatedRig, segmenter: Segmenter) -> None:
    silhouette, truth = _watches(rig, segmenter)
    assert silhouette.check(_image(rig)) is None and truth.check(rig.truth(segmentation=False)) is None
    assert silhouette.last_iou > 0.95, "the settled tower matches its first image"
    sim = rig.sim
    upper = [sim.block_body(BlockId(layer, p)) for layer in range(9, sim.spec.layers) for p in Position]
    sim.data.xfrc_applied[upper, 0] = 0.08  # newtons along +x on each block of the upper half: a shove
    sim.step_for(0.2)
    sim.data.xfrc_applied[upper] = 0.0
    sim.step_for(2.8)  # it falls under gravity alone
    assert truth.check(rig.truth(segmentation=False)) == Termination.TOWER_TOPPLED, "the physics toppled it"
    assert silhouette.check(_image(rig)) == Termination.TOWER_TOPPLED
    assert silhouette.last_iou < silhouette.config.min_iou


def test_a_block_pushed_out_is_no_topple(rig: EmulatedRig, segmenter: Segmenter) -> None:
    silhouette, truth = _watches(rig, segmenter)
    sim = rig.sim
    block = BlockId(5, Position.LEFT)
    pose = sim.block_pose(block)
    axis = np.array([np.cos(pose.yaw), np.sin(pose.yaw), 0.0])
    sim.teleport_block(block, pose.position + 0.03 * axis, pose.quaternion)
    sim.step_for(0.5)
    assert truth.check(rig.truth(segmentation=False)) is None
    assert silhouette.check(_image(rig)) is None
    assert silhouette.last_iou > silhouette.config.min_iou
