"""The segmentation interface shared by every segmenter, and how a segmentation is scored.

A :class:`Segmenter` maps a colour patch to instance labels; the classical OpenCV baseline
(:mod:`jenga_core.perception.classical`) and a learned network implement it the same way.
Scores match predicted instances to ground-truth ones one-to-one (Hungarian matching on IoU,
``scipy.optimize.linear_sum_assignment``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.optimize import linear_sum_assignment

RECALL_IOU = 0.5
"""IoU (a fraction) at or above which a matched true instance counts as recalled."""


class Segmenter(Protocol):
    """Segments the blocks of a patch of the tower."""

    def segment(self, patch: np.ndarray) -> np.ndarray:
        """Instance labels of ``patch`` (h, w, 3) uint8 RGB: (h, w) int32, 0 the background and
        1..n the instances found (any order; one label per block)."""
        ...


def iou_matrix(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IoU of every predicted instance with every true instance.

    ``pred`` and ``truth`` are (h, w) integer label images, 0 background. Returns the IoU matrix
    (n_pred, n_truth) float64, the predicted labels (n_pred,) and the true labels (n_truth,) its
    rows and columns stand for (sorted, background excluded).
    """
    if pred.shape != truth.shape:
        raise ValueError(f"label images differ in shape: {pred.shape} vs {truth.shape}")
    p_labels, p_inv = np.unique(pred, return_inverse=True)
    t_labels, t_inv = np.unique(truth, return_inverse=True)
    n_p, n_t = len(p_labels), len(t_labels)
    counts = np.bincount(p_inv.ravel() * n_t + t_inv.ravel(), minlength=n_p * n_t).reshape(n_p, n_t)
    p_keep, t_keep = p_labels != 0, t_labels != 0
    area_p = counts.sum(axis=1)[p_keep]
    area_t = counts.sum(axis=0)[t_keep]
    inter = counts[np.ix_(p_keep, t_keep)].astype(float)
    union = area_p[:, None] + area_t[None, :] - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    return iou, p_labels[p_keep], t_labels[t_keep]


@dataclass(frozen=True)
class SegmentationScore:
    """How a segmentation matches the truth.

    ``mean_iou``: mean over true instances of the IoU with the predicted instance matched to it (0
    when none is); ``matched_iou``: mean IoU over matched pairs only; ``recall``: share of true
    instances matched with IoU >= :data:`RECALL_IOU`; ``n_truth`` / ``n_pred``: instance counts (true instances
    smaller than ``min_area`` pixels are left out).
    """

    mean_iou: float
    matched_iou: float
    recall: float
    n_truth: int
    n_pred: int


def match_instances(pred: np.ndarray, truth: np.ndarray, min_area: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching maximising the summed IoU: (pairs (k, 2) of (pred label, true label),
    their IoUs (k,)). Pairs without overlap are not matches. True instances under ``min_area``
    pixels are ignored."""
    iou, p_labels, t_labels = iou_matrix(pred, truth)
    if min_area > 0:
        areas = np.bincount(truth.ravel().astype(np.int64), minlength=int(t_labels.max(initial=0)) + 1)[t_labels]
        keep = areas >= min_area
        iou, t_labels = iou[:, keep], t_labels[keep]
    if iou.size == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    rows, cols = linear_sum_assignment(-iou)
    good = iou[rows, cols] > 0
    rows, cols = rows[good], cols[good]
    pairs = np.stack([p_labels[rows], t_labels[cols]], axis=1).astype(np.int64)
    return pairs, iou[rows, cols]


def score_segmentation(pred: np.ndarray, truth: np.ndarray, min_area: int = 0) -> SegmentationScore:
    """Score predicted labels against true labels (both (h, w) integer, 0 background)."""
    _, ious = match_instances(pred, truth, min_area)
    t_labels, t_areas = np.unique(truth[truth != 0], return_counts=True)
    n_truth = int(np.sum(t_areas >= min_area)) if min_area > 0 else len(t_labels)
    n_pred = len(np.unique(pred[pred != 0]))
    return SegmentationScore(
        mean_iou=float(ious.sum() / n_truth) if n_truth else float("nan"),
        matched_iou=float(ious.mean()) if len(ious) else float("nan"),
        recall=float(np.sum(ious >= RECALL_IOU) / n_truth) if n_truth else float("nan"),
        n_truth=n_truth,
        n_pred=n_pred,
    )


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two boolean masks of one shape (0 when both are empty)."""
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0
