from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from jenga_core.perception.classical import ClassicalSegmenter
from jenga_core.perception.segment import score_segmentation
from jenga_core.perception.segnet import (
    BACKGROUND,
    INTERIOR,
    SEAM,
    SegNet,
    SegNetConfig,
    SegNetSegmenter,
    SegNetSegmenterConfig,
    instances_from_classes,
    load_segnet,
    save_segnet,
    seam_targets,
)
from jenga_core.perception.synthetic import SyntheticConfig
from jenga_core.perception.train_segnet import TrainConfig, render_patches, train_segnet
from tests.jenga_core.perception.conftest import PlainFrame

SHIPPED = Path(__file__).resolve().parents[3] / "data" / "perception" / "segnet.npz"


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def test_shipped_weights_segment_the_rig_view(plain_frame: PlainFrame) -> None:
    net, meta = load_segnet(SHIPPED)
    assert meta["training"]["config"]["seed"] == 0 and meta["training"]["validation_iou"] > 0.5
    assert sum(p.numel() for p in net.parameters()) < 150_000
    image, labels, _ = plain_frame.frame.patch()
    pred = SegNetSegmenter(net).segment(image)
    assert pred.shape == (280, 280) and pred.dtype == np.int32
    assert pred.min() == 0 and set(np.unique(pred)) == set(range(int(pred.max()) + 1))
    learned = score_segmentation(pred, labels, min_area=30)
    classical = score_segmentation(ClassicalSegmenter().segment(image), labels, min_area=30)
    # Measured here: 0.93 IoU and recall 1.0, against the classical baseline's 0.28.
    assert learned.mean_iou > 0.85
    assert learned.mean_iou > classical.mean_iou + 0.4
    assert learned.recall > 0.9


def test_save_load_round_trip_gives_identical_outputs(tmp_path: Path) -> None:
    torch.manual_seed(3)
    net = SegNet(SegNetConfig(channels=(4, 8, 8)))
    # Make the batch-norm running statistics non-trivial, so that they must be stored too.
    net.train()
    with torch.no_grad():
        net(torch.rand(2, 3, 32, 32))
    net.eval()
    path = tmp_path / "net.npz"
    save_segnet(path, net, {"note": "round trip"})
    loaded, meta = load_segnet(path)
    assert meta["training"] == {"note": "round trip"} and loaded.config == net.config
    patch = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    a, b = SegNetSegmenter(net), SegNetSegmenter(loaded)
    np.testing.assert_array_equal(a.probabilities(patch), b.probabilities(patch))
    np.testing.assert_array_equal(a.segment(patch), b.segment(patch))


def test_corrupt_or_foreign_files_raise_value_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="not a readable"):
        load_segnet(junk)
    good = tmp_path / "good.npz"
    save_segnet(good, SegNet(SegNetConfig(channels=(4, 8))))
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError):
        load_segnet(truncated)
    no_meta = tmp_path / "no_meta.npz"
    np.savez(no_meta, x=np.zeros(3))
    with pytest.raises(ValueError, match="no metadata"):
        load_segnet(no_meta)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, metadata=np.array('{"kind": "bnn", "format_version": 1}'))
    with pytest.raises(ValueError, match="'bnn'"):
        load_segnet(foreign)
    # Weights that do not fit the network the metadata describes.
    with np.load(good) as npz:
        entries = {k: npz[k] for k in npz.files}
    entries["metadata"] = np.array(str(entries["metadata"]).replace("[4, 8]", "[4, 16]"))
    mismatched = tmp_path / "mismatched.npz"
    np.savez(mismatched, **entries)
    with pytest.raises(ValueError, match="do not fit"):
        load_segnet(mismatched)
    with pytest.raises(ValueError, match="not a readable"):
        load_segnet(tmp_path / "missing.npz")


def test_seam_targets_mark_pixels_next_to_another_block() -> None:
    labels = np.zeros((8, 10), np.int32)
    labels[1:7, 1:5] = 1
    labels[1:7, 5:9] = 2
    t = seam_targets(labels, seam=1)
    assert (t[labels == 0] == BACKGROUND).all()
    assert (t[1:7, 4:6] == SEAM).all()
    assert (t[1:7, 1:4] == INTERIOR).all() and (t[1:7, 6:9] == INTERIOR).all()


def test_instances_grow_interiors_over_the_seam() -> None:
    classes = np.zeros((20, 30), np.int64)
    classes[2:18, 2:28] = INTERIOR
    classes[2:18, 14:16] = SEAM
    seam_prob = (classes == SEAM).astype(np.float32)
    out = instances_from_classes(classes, seam_prob, SegNetSegmenterConfig())
    assert out.dtype == np.int32 and set(np.unique(out)) == {0, 1, 2}
    assert ((out > 0) == (classes > 0)).all()
    left, right = out[10, 5], out[10, 25]
    assert left != right and (out[2:18, 2:14] == left).all() and (out[2:18, 16:28] == right).all()


def test_a_tiny_training_run_reduces_the_loss() -> None:
    data = render_patches(4, seed=21)
    assert data.images.shape == (4, 280, 280, 3) and data.targets.max() == SEAM
    config = TrainConfig(
        seed=1, frames=4, epochs=12, batch=4, crop=96, lr=1e-2, final_lr=1e-3, net=SegNetConfig(channels=(8, 16, 16))
    )
    _, report = train_segnet(config, data)
    assert len(report.losses) == 12
    # Seeded: the last three epochs average about 0.62 of the first here.
    assert np.mean(report.losses[-3:]) < 0.75 * report.losses[0]


def test_plain_disturbed_patches_show_slid_blocks_in_the_rig_look() -> None:
    cfg = SyntheticConfig(max_moved=0, min_pushed=2, max_pushed=2, frames_per_tower=3)
    built = render_patches(3, seed=8, config=cfg, plain_share=1.0)
    slid = render_patches(3, seed=8, config=cfg, plain_share=1.0, plain_disturbed=True)
    # The tower as built: the same frame three times; disturbed: blocks slid out, differently each frame.
    assert np.array_equal(built.labels[0], built.labels[1]) and np.array_equal(built.images[0], built.images[2])
    assert all(not np.array_equal(s, built.labels[0]) for s in slid.labels)
    assert not np.array_equal(slid.labels[0], slid.labels[1])
