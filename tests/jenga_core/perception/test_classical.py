from __future__ import annotations

import numpy as np

from jenga_core.perception.classical import ClassicalSegmenter
from jenga_core.perception.segment import score_segmentation
from jenga_core.perception.synthetic import synthetic_frames
from tests.jenga_core.perception.conftest import PlainFrame


def test_classical_segments_the_rig_view(plain_frame: PlainFrame) -> None:
    image, labels, _ = plain_frame.frame.patch()
    pred = ClassicalSegmenter().segment(image)
    assert pred.shape == (280, 280) and pred.dtype == np.int32
    score = score_segmentation(pred, labels, min_area=30)
    assert score.mean_iou > 0.2
    # The tower's outline itself is found well.
    assert np.count_nonzero((pred > 0) & (labels > 0)) / np.count_nonzero((pred > 0) | (labels > 0)) > 0.75


def test_classical_on_synthetic_frames() -> None:
    frames = [f.patch() for f in synthetic_frames(3, seed=11)]
    ious = [score_segmentation(ClassicalSegmenter().segment(im), lab, min_area=30).mean_iou for im, lab, _ in frames]
    assert float(np.mean(ious)) > 0.2
