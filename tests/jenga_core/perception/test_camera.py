from __future__ import annotations

import numpy as np

from jenga_core.perception.camera import Camera, crop_patch
from jenga_core.perception.layout import layout_centre, nominal_slots
from jenga_core.sim.blocks import BlockId
from tests.jenga_core.perception.conftest import PlainFrame


def test_camera_matches_the_rig(plain_frame: PlainFrame) -> None:
    sim = plain_frame.tower.sim
    cam = Camera.from_sim(sim)
    assert (cam.width, cam.height) == (640, 480)
    assert np.isclose(np.degrees(cam.fovy), 45.0)
    # The rig looks at the tower: the origin is in front of it and inside the image.
    uv = cam.project(np.array([[0.0, 0.0, 0.13]]))[0]
    assert cam.depth(np.zeros((1, 3)))[0] > 0.4
    assert 0 < uv[0] < 640 and 0 < uv[1] < 480


def test_visible_end_faces_project_into_their_own_masks(plain_frame: PlainFrame) -> None:
    """The centre of each block's camera-side end face projects into that block's rendered mask."""
    sim, frame = plain_frame.tower.sim, plain_frame.frame
    cam = frame.camera
    inside = 0
    blocks = [BlockId.from_index(i) for i in range(3, 3 * (sim.spec.layers - 1))]
    for block in blocks:
        pose = sim.block_pose(block)
        axis = np.array([np.cos(pose.yaw), np.sin(pose.yaw), 0.0])
        face = pose.position + axis * sim.spec.block(block).length / 2 * 0.98
        u, v = np.round(cam.project(face[None])[0]).astype(int)
        inside += int(frame.labels[v, u] == block.index + 1)
    assert inside >= 0.95 * len(blocks)


def test_crop_is_280_with_the_tower_at_the_centre(plain_frame: PlainFrame) -> None:
    frame = plain_frame.frame
    centre = layout_centre(nominal_slots(plain_frame.tower.sim.spec))
    patch, offset = crop_patch(frame.image, frame.camera, centre)
    labels, _ = crop_patch(frame.labels, frame.camera, centre)
    assert patch.shape == (280, 280, 3) and patch.dtype == np.uint8
    assert np.array_equal(patch, frame.image[offset[1] : offset[1] + 280, offset[0] : offset[0] + 280])
    rows, cols = np.nonzero(labels)
    assert abs(0.5 * (cols.min() + cols.max()) - 139.5) < 20
    assert abs(0.5 * (rows.min() + rows.max()) - 139.5) < 20
    assert len(np.unique(labels)) > 45  # nearly the whole tower is in the patch


def test_crop_pads_outside_the_image(plain_frame: PlainFrame) -> None:
    frame = plain_frame.frame
    corner = np.array([0.0, 0.0, 0.0])
    image = np.full((480, 640), 7, np.uint8)
    far = frame.camera.project(corner[None])[0]
    patch, offset = crop_patch(image, frame.camera, corner, size=2000)
    assert patch.shape == (2000, 2000)
    assert patch.max() == 7 and patch.min() == 0
    assert np.count_nonzero(patch) == 480 * 640
    assert np.allclose(offset + 999.5, far, atol=1.0)
