from __future__ import annotations

import numpy as np
import pytest

from jenga_core.perception.synthetic import FrameRenderer, SyntheticConfig, synthetic_frames
from tests.conftest import SettledTower


def test_instance_labels_are_the_blocks() -> None:
    frames = list(synthetic_frames(3, seed=4))
    assert len(frames) == 3
    for f in frames:
        assert f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8
        assert f.labels.shape == (480, 640) and f.labels.dtype == np.int32
        labels = np.unique(f.labels)
        assert labels.min() == 0 and labels.max() <= 54
        assert len(labels) - 1 >= 40  # most of the 54 blocks show
        image, patch_labels, _ = f.patch()
        assert image.shape == (280, 280, 3) and patch_labels.shape == (280, 280)
    # Randomised: the camera moves and the images differ.
    assert not np.allclose(frames[0].camera.position, frames[1].camera.position)
    assert np.abs(frames[0].image.astype(int) - frames[1].image.astype(int)).mean() > 5


def test_randomising_leaves_the_callers_model_alone(settled_tower: SettledTower) -> None:
    sim = settled_tower.fresh()
    before = (sim.model.geom_rgba.copy(), sim.model.cam_pos.copy(), sim.model.light_pos.copy(), sim.data.qpos.copy())
    with FrameRenderer(sim.model, sim.spec) as renderer:
        frame = renderer.render(sim.data, np.random.default_rng(0))
    after = (sim.model.geom_rgba, sim.model.cam_pos, sim.model.light_pos, sim.data.qpos)
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    assert frame.labels.max() <= sim.n_blocks


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="light_at_camera"):
        SyntheticConfig(light_at_camera=2.0)
    with pytest.raises(ValueError, match="image size"):
        SyntheticConfig(width=0)
