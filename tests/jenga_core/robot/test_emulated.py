from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from jenga_core.perception.camera import Camera
from jenga_core.primitives.push import PushConfig, pre_contact
from jenga_core.primitives.records import ExtractionEnd
from jenga_core.robot.emulated import BACKGROUND, EmulatedRig, EmulatedRigConfig
from jenga_core.robot.interface import EmergencyStop, Motion, RobotError, RobotObservation, check_observation
from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.tower import TowerSim

W, H = 640, 480


def _hold(rig: EmulatedRig, duration: float) -> None:
    rig.send(Motion(rig.truth(segmentation=False).finger_position, duration))


def _corners(sim: TowerSim, block: BlockId) -> np.ndarray:
    """The block's 8 corners, world frame (8, 3), metres."""
    dim = sim.spec.block(block)
    half = np.array([dim.length, dim.width, dim.height]) / 2
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    rot = sim.data.xmat[sim.block_body(block)].reshape(3, 3)
    return sim.block_pose(block).position + (signs * half) @ rot.T


def test_an_observation_has_the_schema_and_sensible_values(rig: EmulatedRig) -> None:
    obs = rig.observe()
    check_observation(obs, EmulatedRig.observation_features())
    assert obs.image is not None and obs.image.shape == (H, W, 3) and obs.image.dtype == np.uint8
    assert obs.image.std() > 10  # not blank: a lit tower on a table
    assert (obs.image.max(axis=2) > 100).mean() > 0.01
    park = np.asarray(rig.sim.finger.park)
    assert np.linalg.norm(obs.finger_position - park) < 0.001  # metres: the probe waits at its park pose
    assert np.linalg.norm(obs.force[:2]) < 0.2  # newtons: nothing touched
    assert obs.time == pytest.approx(rig.sim.time)
    assert rig.observe(image=False).image is None


def test_the_force_is_low_pass_filtered(rig: EmulatedRig) -> None:
    sd = rig.config.noise.force_sd
    readings = []
    for _ in range(200):
        _hold(rig, 0.01)
        readings.append(rig.observe(image=False).force)
    forces = np.array(readings)
    var = forces.var(axis=0)
    assert np.all(var < sd**2 / 4), f"filtered force variance {var} N^2 against raw {sd**2} N^2"
    assert np.all(var > 0)  # the noise is there, only filtered
    exact = rig.truth(segmentation=False).force
    np.testing.assert_allclose(forces.mean(axis=0), exact, atol=0.02)


def test_a_motion_moves_the_finger_to_its_target(rig: EmulatedRig) -> None:
    start = rig.truth(segmentation=False).finger_position
    target = start + np.array([0.01, 0.02, 0.0])
    rig.send(Motion(target, 0.002))  # one physics step: under way, not there
    one_step = rig.truth(segmentation=False).finger_position
    assert 0 < np.linalg.norm(one_step - start) < 0.5 * np.linalg.norm(target - start)
    rig.send(Motion(target, 0.3))
    assert np.linalg.norm(rig.truth(segmentation=False).finger_position - target) < 0.0005
    assert np.linalg.norm(rig.observe(image=False).finger_position - target) < 0.001
    with pytest.raises(RobotError, match="outside the rig's workspace"):
        rig.send(Motion(np.array([1.0, 0.0, 0.1]), 0.01))


def test_the_emergency_stop_latches_until_reset_or_reconnect(rig: EmulatedRig) -> None:
    rig.stop()
    for _ in range(2):
        with pytest.raises(EmergencyStop, match="emergency-stopped"):
            rig.send(Motion(np.array([0.0, -0.2, 0.05]), 0.01))
        with pytest.raises(EmergencyStop, match=r"reset\(\) or reconnect"):
            rig.observe()
    assert rig.truth(segmentation=False).time == pytest.approx(rig.sim.time)  # scoring still works
    rig.reset()
    assert isinstance(rig.observe(image=False), RobotObservation)
    rig.stop()
    rig.disconnect()
    rig.connect()
    _hold(rig, 0.01)


def test_a_stop_during_a_motion_ends_it_at_the_next_step(rig: EmulatedRig) -> None:
    t0 = rig.sim.time
    steps = []

    def press_stop_after_ten_steps(sim: TowerSim) -> None:
        steps.append(sim.time)
        if len(steps) == 10:
            rig.stop()

    stop_watching = rig.sim.watch(press_stop_after_ten_steps)
    try:
        with pytest.raises(EmergencyStop):
            rig.send(Motion(rig.sim.finger_position() + np.array([0.0, 0.05, 0.0]), 1.0))
    finally:
        stop_watching()
    assert len(steps) == 10 and rig.sim.time - t0 == pytest.approx(10 * rig.sim.physics.timestep)
    # Parked: the servo target is where the fingertip stopped, not the motion's target.
    np.testing.assert_allclose(rig.sim.finger_target(), rig.sim.finger_position(), atol=1e-9)


def test_only_stop_may_come_from_another_thread(rig: EmulatedRig) -> None:
    errors: list[Exception] = []

    def observe_elsewhere() -> None:
        try:
            rig.observe()
        except RobotError as err:
            errors.append(err)

    worker = threading.Thread(target=observe_elsewhere)
    worker.start()
    worker.join()
    assert len(errors) == 1 and "does not own the rig" in str(errors[0])
    stopper = threading.Thread(target=rig.stop)
    stopper.start()
    stopper.join()
    with pytest.raises(EmergencyStop):
        _hold(rig, 0.01)


def test_a_reconnect_keeps_the_tower_as_it_stands(rig: EmulatedRig) -> None:
    target = rig.sim.finger_position() + np.array([0.0, 0.01, 0.0])
    rig.send(Motion(target, 0.2))
    before = rig.truth(segmentation=False)
    rig.disconnect()
    assert not rig.is_connected
    rig.connect()
    after = rig.truth(segmentation=False)
    assert after.time == before.time
    np.testing.assert_array_equal(after.block_positions, before.block_positions)
    np.testing.assert_allclose(rig.sim.finger_target(), after.finger_position)


def _loose_visible_block(rig: EmulatedRig, seg: np.ndarray) -> BlockId:
    loads = rig.sim.block_loads()
    for block in rig.sim.spec.playable_blocks():
        if 2 <= block.layer <= 10 and loads[block.index] < 0.001 and (seg == block.index).sum() > 150:
            return block
    raise LookupError("no loose visible block")


def _push_out(rig: EmulatedRig, block: BlockId, distance: float) -> None:
    """Push ``block`` along its long axis by ``distance`` with 1 mm motions (the push primitive's
    pace), then take the probe back to its park pose (emulator-only teleport)."""
    config = PushConfig()
    frame, start = pre_contact(rig.sim, block, 0.0, config)
    rig.sim.teleport_finger(start)
    local = frame.to_frame(start)
    for _ in range(round((distance + config.standoff) / config.step_length)):
        local[0] += config.step_length
        rig.send(Motion(frame.to_world(local), config.step_length / config.speed))
    rig.sim.teleport_finger(np.asarray(rig.sim.finger.park))
    _hold(rig, 0.1)


def test_the_image_and_the_masks_change_when_a_block_is_pushed_out(rig: EmulatedRig) -> None:
    first = rig.observe().image
    seg_before = rig.truth().segmentation
    assert first is not None and seg_before is not None
    block = _loose_visible_block(rig, seg_before)
    _hold(rig, 0.5)
    still = rig.observe().image
    assert still is not None
    changed_still = (np.abs(still.astype(int) - first).max(axis=2) > 30).sum()
    centre_before = rig.sim.block_pose(block).position
    _push_out(rig, block, 0.03)
    centre_after = rig.sim.block_pose(block).position
    assert np.linalg.norm(centre_after - centre_before) > 0.02  # it came out (ground truth)
    pushed = rig.observe().image
    seg_after = rig.truth().segmentation
    assert pushed is not None and seg_after is not None
    changed_pushed = (np.abs(pushed.astype(int) - first).max(axis=2) > 30).sum()
    assert changed_still < 20, changed_still  # pixels: the tower standing still looks the same
    assert changed_pushed > 200, changed_pushed
    # The block's mask moves the way its projected centre does.
    model, data = rig.sim.model, rig.sim.data
    proj = Camera.from_mujoco(model, data, "rig", W, H).project(np.stack([centre_before, centre_after]))
    moved = []
    for seg in (seg_before, seg_after):
        rows, cols = np.nonzero(seg == block.index)
        moved.append(np.array([cols.mean(), rows.mean()]))
    mask_shift, proj_shift = moved[1] - moved[0], proj[1] - proj[0]
    cosine = mask_shift @ proj_shift / (np.linalg.norm(mask_shift) * np.linalg.norm(proj_shift))
    assert cosine > 0.8 and np.linalg.norm(mask_shift) > 5


def test_each_visible_block_mask_lies_where_the_block_projects(rig: EmulatedRig) -> None:
    truth = rig.truth()
    seg = truth.segmentation
    assert seg is not None and seg.shape == (H, W) and seg.dtype == np.int32
    assert seg.min() == BACKGROUND and (seg == BACKGROUND).mean() > 0.5  # mostly table and sky
    sim = rig.sim
    camera = Camera.from_sim(sim, "rig", W, H)
    seen = [i for i in range(sim.n_blocks) if (seg == i).any()]
    assert len(seen) >= 40  # the camera sees most blocks; hidden ones may be absent
    kernel = np.ones((5, 5), np.uint8)
    for index in seen:
        block = BlockId.from_index(index)
        uv = camera.project(_corners(sim, block))  # pixel centres at whole (u, v): filled as they are
        hull = np.zeros((H, W), np.uint8)
        cv2.fillConvexPoly(hull, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
        inside = cv2.dilate(hull, kernel)[seg == index]
        assert inside.mean() > 0.99, f"{block}: {1 - inside.mean():.1%} of its mask outside its projection"
    # The bottom-middle block shows only its end face towards the camera: the mask's centroid
    # is that face's projected centre.
    block = BlockId(0, Position.MIDDLE)
    pose = sim.block_pose(block)
    axis = sim.data.xmat[sim.block_body(block)].reshape(3, 3)[:, 0]
    faces = [pose.position + s * axis * sim.spec.block(block).length / 2 for s in (-1, 1)]
    cam = sim.data.cam_xpos[sim.model.camera("rig").id]
    face = max(faces, key=lambda f: float((f - pose.position) @ (cam - f)))
    rows, cols = np.nonzero(seg == block.index)
    centroid = np.array([cols.mean(), rows.mean()])
    expected = camera.project(face)[0]
    assert np.linalg.norm(centroid - expected) < 2.0, (centroid, expected)


def _session(rig: EmulatedRig) -> list[RobotObservation]:
    out = [rig.observe()]
    start = out[0].finger_position
    for k in range(3):
        rig.send(Motion(start + np.array([0.0, 0.003 * (k + 1), 0.0]), 0.02))
        out.append(rig.observe(image=k == 2))
    return out


def _assert_same(a: list[RobotObservation], b: list[RobotObservation]) -> None:
    for x, y in zip(a, b, strict=True):
        assert x.time == y.time
        np.testing.assert_array_equal(x.force, y.force)
        np.testing.assert_array_equal(x.finger_position, y.finger_position)
        assert (x.image is None) == (y.image is None)
        if x.image is not None and y.image is not None:
            np.testing.assert_array_equal(x.image, y.image)


def test_the_same_seed_gives_the_same_observations() -> None:
    rigs = [EmulatedRig(EmulatedRigConfig(seed=3)) for _ in range(2)]
    for r in rigs:
        r.connect()
    try:
        first, second = (_session(r) for r in rigs)
        _assert_same(first, second)
        rigs[1].reset()  # the same tower again, restored
        again = _session(rigs[1])
        np.testing.assert_array_equal(again[-1].image, first[-1].image)
        rigs[1].reset(4)  # another tower: other blocks, other noise
        other = rigs[1].observe()
        assert other.image is not None and first[0].image is not None
        assert not np.array_equal(other.image, first[0].image)
        assert not np.array_equal(other.force, first[0].force)
    finally:
        for r in rigs:
            r.disconnect()


def test_real_time_pacing_takes_at_least_the_simulated_time() -> None:
    rig = EmulatedRig(EmulatedRigConfig(seed=1, real_time=True, settle_time=0.0))
    rig.connect()
    try:
        t0 = rig.observe(image=False).time
        wall0 = time.perf_counter()
        _hold(rig, 0.1)
        wall = time.perf_counter() - wall0
        simulated = rig.observe(image=False).time - t0
        assert simulated == pytest.approx(0.1)
        assert wall >= simulated
    finally:
        rig.disconnect()


def _pushed_out(rig: EmulatedRig, block: BlockId, distance: float) -> None:
    pose = rig.sim.block_pose(block)
    axis = np.array([np.cos(pose.yaw), np.sin(pose.yaw), 0.0])
    rig.sim.teleport_block(block, pose.position + distance * axis, pose.quaternion)


def test_the_gripper_places_a_pushed_out_block_in_the_slot_asked_for(rig: EmulatedRig) -> None:
    block, top = BlockId(6, Position.MIDDLE), rig.sim.spec.layers
    _pushed_out(rig, block, 0.036)
    record = rig.extract_place(block, (top, int(Position.RIGHT)))
    assert record.end == ExtractionEnd.PLACED and record.slot == (top, int(Position.RIGHT))
    placed = rig.truth(segmentation=False).block_positions[block.index]
    right_of_centre = placed[0] if top % 2 == 1 else placed[1]
    assert right_of_centre > 0.015 and placed[2] > rig.calibration().spec.layers * 0.014
    with pytest.raises(RobotError, match="not free"):
        rig.extract_place(BlockId(8, Position.MIDDLE), (top, int(Position.RIGHT)))
    calibration = rig.calibration()
    assert calibration.spec is rig.sim.spec and calibration.finger_radius == rig.sim.finger.radius
    np.testing.assert_allclose(calibration.camera.position, rig.sim.data.cam_xpos[rig.sim.model.camera("rig").id])


def test_a_stop_from_another_thread_ends_an_extraction_at_the_next_step(rig: EmulatedRig) -> None:
    block = BlockId(6, Position.MIDDLE)
    _pushed_out(rig, block, 0.036)
    steps: list[float] = []

    def stop_from_elsewhere_after_five_steps(sim: TowerSim) -> None:
        steps.append(sim.time)
        if len(steps) == 5:
            pressing = threading.Thread(target=rig.stop)
            pressing.start()
            pressing.join()

    stop_watching = rig.sim.watch(stop_from_elsewhere_after_five_steps)
    try:
        with pytest.raises(EmergencyStop, match=r"extract_place\(\) refused"):
            rig.extract_place(block, (rig.sim.spec.layers, 0))
    finally:
        stop_watching()
    assert len(steps) == 5, "not one physics step after the stop"
    with pytest.raises(EmergencyStop):
        rig.extract_place(block, (rig.sim.spec.layers, 0))
