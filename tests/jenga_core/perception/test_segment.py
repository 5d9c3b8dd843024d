from __future__ import annotations

import numpy as np
import pytest

from jenga_core.perception.segment import iou_matrix, mask_iou, match_instances, score_segmentation


def _truth() -> np.ndarray:
    t = np.zeros((10, 10), np.int32)
    t[0:4, 0:4] = 1  # 16 px
    t[6:10, 6:10] = 2  # 16 px
    t[0:2, 8:10] = 3  # 4 px
    return t


def test_iou_matrix_on_hand_made_masks() -> None:
    t = _truth()
    p = np.zeros_like(t)
    p[0:4, 0:2] = 7  # half of instance 1: IoU 8/16
    p[6:10, 5:10] = 9  # instance 2 plus a column: IoU 16/20
    iou, p_labels, t_labels = iou_matrix(p, t)
    assert list(p_labels) == [7, 9] and list(t_labels) == [1, 2, 3]
    assert iou == pytest.approx(np.array([[0.5, 0.0, 0.0], [0.0, 0.8, 0.0]]))


def test_hungarian_matching_and_scores() -> None:
    t = _truth()
    p = np.zeros_like(t)
    p[0:4, 0:2] = 7
    p[6:10, 5:10] = 9
    p[0:4, 2:4] = 5  # the other half of instance 1: also IoU 0.5, only one may match
    pairs, ious = match_instances(p, t)
    assert len(pairs) == 2
    assert {tuple(r) for r in pairs} & {(9, 2)} == {(9, 2)}
    assert sorted(ious) == pytest.approx([0.5, 0.8])
    s = score_segmentation(p, t)
    assert s.n_truth == 3 and s.n_pred == 3
    assert s.mean_iou == pytest.approx((0.5 + 0.8) / 3)
    assert s.matched_iou == pytest.approx(0.65)
    assert s.recall == pytest.approx(2 / 3)
    # Leaving out the small instance 3 (4 px):
    assert score_segmentation(p, t, min_area=5).mean_iou == pytest.approx(0.65)


def test_perfect_and_empty() -> None:
    t = _truth()
    assert score_segmentation(t * 3, t).mean_iou == pytest.approx(1.0)
    assert score_segmentation(np.zeros_like(t), t).mean_iou == 0.0
    assert mask_iou(t == 1, t == 1) == 1.0 and mask_iou(t == 1, t == 2) == 0.0
    with pytest.raises(ValueError, match="shape"):
        iou_matrix(t, t[:5])
