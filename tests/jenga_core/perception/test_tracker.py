from __future__ import annotations

import numpy as np
import pytest

from jenga_core.perception.camera import Camera, crop_patch
from jenga_core.perception.layout import Slot, nominal_slots
from jenga_core.perception.synthetic import FrameRenderer
from jenga_core.perception.tracker import PushTracker, TrackerConfig
from jenga_core.primitives.push import SteppedPush
from jenga_core.sim.blocks import BlockId, Position
from tests.conftest import SettledTower


def test_tracker_follows_a_real_push(tower: SettledTower) -> None:
    """The pushed block's smoothed poses over a short real push, from MuJoCo's masks."""
    sim = tower.sim
    block = tower.loose_block(max_layer=6)
    slots = nominal_slots(sim.spec)
    labels: list[np.ndarray] = []
    truth: list[np.ndarray] = []
    with FrameRenderer(sim.model, sim.spec) as renderer, SteppedPush(sim, block, 0.0) as stepped:
        while stepped.end is None and len(labels) < 15:
            stepped.step(np.zeros(3))
            frame = renderer.render(sim.data)
            labels.append(frame.labels)
            pose = sim.block_pose(block)
            truth.append(slots[block.index].to_layer(pose.position, pose.yaw))
        stepped.finish()
    truth_arr = np.array(truth)
    assert truth_arr[-1, 0] > 0.008  # the block did move
    tracker = PushTracker(frame.camera, slots, block)
    for lab in labels:
        tracker.add_labels(crop_patch(lab, frame.camera, tracker.centre)[0])
    poses = tracker.track()
    assert len(poses) == len(labels)
    true_xy = _world_xy(slots, block, truth_arr)
    pos_err = np.array([np.linalg.norm(p.position[:2] - xy) for p, xy in zip(poses, true_xy, strict=True)])
    yaw_err = np.degrees(np.abs([p.state[2] - t[2] for p, t in zip(poses, truth_arr, strict=True)]))
    assert np.median(pos_err) < 0.002
    assert np.median(yaw_err) < 2.0
    assert poses[-1].state[0] > 0.006  # it saw the block come out


def _world_xy(slots: list[Slot], block: BlockId, states: np.ndarray) -> np.ndarray:
    centres, _ = slots[block.index].to_world(states)
    return centres[:, :2]


def test_a_merged_segment_drags_the_estimate_at_most_the_window_a_frame(tower: SettledTower) -> None:
    """A segment that merged the block with the layer below (as the learned segmenter does once a
    block protrudes) pulls the estimate along the push; the default window bounds that to 2 mm a
    frame, where the old +-6 mm window let it run three times as far."""
    sim = tower.sim
    slots = nominal_slots(sim.spec)
    block = BlockId(4, Position.RIGHT)
    pose = sim.block_pose(block)
    truth = slots[block.index].to_layer(pose.position, pose.yaw)
    with FrameRenderer(sim.model, sim.spec) as renderer:
        frame = renderer.render(sim.data)
    drift = {}
    for window in ((1, 1, 2), (3, 1, 2)):
        tracker = PushTracker(frame.camera, slots, block, config=TrackerConfig(window=window))
        clean = crop_patch(frame.labels, frame.camera, tracker.centre)[0]
        merged = clean.copy()
        for other in Position:
            merged[merged == BlockId(3, other).index + 1] = block.index + 1
        for labels in [clean] * 3:
            tracker.add_labels(labels)
        start = 1000 * np.linalg.norm(tracker.viterbi.best[:2] - truth[:2])
        for labels in [merged] * 3:
            tracker.add_labels(labels)
        drift[window] = 1000 * np.linalg.norm(tracker.viterbi.best[:2] - truth[:2]) - start
    assert TrackerConfig().window == (1, 1, 2)
    assert 0 < drift[(1, 1, 2)] <= 3 * 2.0 * np.sqrt(2) + 0.5  # 3 frames of at most one cell in x and y
    assert drift[(3, 1, 2)] > 1.5 * drift[(1, 1, 2)]


def _record(
    tower: SettledTower, block: BlockId, samples: int
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray, Camera]:
    """A real straight push of ``block``: MuJoCo's masks, the true layer-frame states (T, 3) and the
    fingertip centres (T, 3) of each frame, and the camera."""
    sim = tower.fresh()
    slots = nominal_slots(sim.spec)
    labels: list[np.ndarray] = []
    truth: list[np.ndarray] = []
    fingers: list[np.ndarray] = []
    with FrameRenderer(sim.model, sim.spec) as renderer, SteppedPush(sim, block, 0.0) as stepped:
        while stepped.end is None and len(labels) < samples:
            stepped.step(np.zeros(3))
            frame = renderer.render(sim.data)
            labels.append(frame.labels)
            fingers.append(sim.finger_position().copy())
            pose = sim.block_pose(block)
            truth.append(slots[block.index].to_layer(pose.position, pose.yaw))
        stepped.finish()
    return labels, np.array(truth), np.array(fingers), frame.camera


def _loose_right_blocks(tower: SettledTower) -> list[BlockId]:
    """Loose side blocks of layer 4 and up (one neighbour: free to turn and slide across)."""
    return [
        b
        for b in tower.sim.spec.playable_blocks()
        if b.layer >= 4 and b.position == Position.RIGHT and tower.loads[b.index] < 0.001
    ]


def test_the_fingertip_holds_the_track_against_segments_merged_with_the_layer_below(tower: SettledTower) -> None:
    """From the 6th frame on, the block's segment is merged with the whole layer below (as the
    learned segmenter merges a protruding block). From the camera alone the estimate runs 15-20 mm
    ahead of the block along the push; held against the fingertip (it may neither penetrate it nor,
    once pushed, leave it) it stays within a few millimetres along the push. Across the face the
    fingertip says less (it may touch anywhere on the face): the error there stays, but smaller."""
    sim = tower.sim
    blocks = _loose_right_blocks(tower)[:3]
    assert len(blocks) == 3
    slots = nominal_slots(sim.spec)
    radius = sim.finger.radius
    for block in blocks:
        labels, truth, fingers, camera = _record(tower, block, 25)
        assert truth[-1, 0] > 0.015  # the block came out
        error = {}
        for with_finger in (False, True):
            tracker = PushTracker(camera, slots, block)
            for k, (lab, finger) in enumerate(zip(labels, fingers, strict=True)):
                patch = crop_patch(lab, camera, tracker.centre)[0].copy()
                if k >= 5:
                    for other in Position:
                        patch[patch == BlockId(block.layer - 1, other).index + 1] = block.index + 1
                tracker.add_labels(patch, (finger, radius) if with_finger else None)
            assert tracker.touched == with_finger
            error[with_finger] = 1000 * (tracker.states()[-1][:2] - truth[-1, :2])
        assert error[False][0] > 10.0, (block, error)  # the camera alone ran ahead along the push
        assert abs(error[True][0]) < 4.0, (block, error)
        assert np.linalg.norm(error[True]) < 0.6 * np.linalg.norm(error[False]), (block, error)


def test_a_track_that_lags_the_fingertip_is_found_again_in_the_recovery_window(tower: SettledTower) -> None:
    """A tracker started 12 mm behind a block the fingertip has pushed (a lost track): no state of
    its +-2 mm window is plausible (all penetrate the fingertip), so the recovery window is searched
    and the estimate lands on the block at once; without the fingertip it stays behind."""
    sim = tower.sim
    block = next(b for b in _loose_right_blocks(tower))
    slots = nominal_slots(sim.spec)
    labels, truth, fingers, camera = _record(tower, block, 20)
    lag = truth[-1] - np.array([0.012, 0.0, 0.0])
    found = PushTracker(camera, slots, block, start=lag)
    patch = crop_patch(labels[-1], camera, found.centre)[0]
    found.add_labels(patch, (fingers[-1], sim.finger.radius))
    assert found.recoveries == [0]
    assert 1000 * np.linalg.norm(found.viterbi.best[:2] - truth[-1, :2]) < 2.5
    behind = PushTracker(camera, slots, block, start=lag)
    behind.add_labels(patch)
    assert behind.recoveries == []
    assert 1000 * np.linalg.norm(behind.viterbi.best[:2] - truth[-1, :2]) > 8.0


def test_tracker_config_refuses_bad_windows_and_tolerances() -> None:
    with pytest.raises(ValueError, match="recovery_window"):
        TrackerConfig(window=(2, 1, 2), recovery_window=(1, 3, 3))
    with pytest.raises(ValueError, match="finger_slack"):
        TrackerConfig(finger_slack=-0.001)
