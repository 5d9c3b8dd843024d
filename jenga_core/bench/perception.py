"""``jenga bench perception``: how well and how fast the perception tracks a pushed block.

Real pushes (:class:`~jenga_core.primitives.push.SteppedPush`, straight at the face centre) of the
loose blocks of a settled tower, a frame rendered from the rig camera every sample; each
segmenter's frames go through :class:`~jenga_core.perception.tracker.PushTracker` and the smoothed
poses are compared with the simulation's. ``ground truth`` is the tracker fed MuJoCo's own
instance masks: the template matching and HMM alone, an upper bound for any segmenter.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from jenga_core.perception.camera import crop_patch
from jenga_core.perception.classical import ClassicalSegmenter
from jenga_core.perception.hmm import HMMConfig
from jenga_core.perception.layout import nominal_slots
from jenga_core.perception.segment import Segmenter, score_segmentation
from jenga_core.perception.synthetic import FrameRenderer, SyntheticConfig, SyntheticFrame, synthetic_frames
from jenga_core.perception.tracker import PushTracker, TrackerConfig
from jenga_core.primitives.push import SteppedPush
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.tower import TowerSim

GROUND_TRUTH = "ground truth"
"""Name of the tracker run on MuJoCo's instance masks."""
_MIN_AREA = 30
"""True instances smaller than this (pixels) are left out of the IoU: slivers no segmenter can see."""


@dataclass(frozen=True)
class TrackingFigures:
    """One segmenter's figures. Errors are medians over the pushes' frames in the first, middle and
    last third of each push (and all frames): planar position error (mm) and yaw error (degrees).
    ``push_iou`` / ``synthetic_iou``: mean instance IoU (:func:`score_segmentation`) on the pushes'
    patches and on randomised synthetic patches; ``ms_per_frame``: median perception time a frame
    (crop, segmentation, segment pick, template scoring, Viterbi step), milliseconds."""

    start_mm: float
    middle_mm: float
    end_mm: float
    all_mm: float
    start_deg: float
    middle_deg: float
    end_deg: float
    all_deg: float
    argmax_all_mm: float
    argmax_all_deg: float
    push_iou: float
    synthetic_iou: float
    ms_per_frame: float


@dataclass(frozen=True)
class PerceptionBench:
    """Figures of the perception on ``pushes`` pushes of tower ``seed`` (``frames`` frames in all)."""

    seed: int
    pushes: int
    frames: int
    blocks: tuple[str, ...]
    length_unit: float
    figures: dict[str, TrackingFigures] = field(default_factory=dict)


@dataclass
class _Push:
    block: BlockId
    images: list[np.ndarray]
    labels: list[np.ndarray]
    truth: np.ndarray  # (T, 3) layer-frame states
    camera_frame: SyntheticFrame


def _loose_blocks(sim: TowerSim, n: int, min_layer: int) -> list[BlockId]:
    loads = sim.block_loads()
    loose = [b for b in sim.spec.playable_blocks() if b.layer >= min_layer and loads[b.index] < 1e-3]
    return loose[:n]


def _record_pushes(sim: TowerSim, blocks: list[BlockId], steps: int) -> list[_Push]:
    slots = nominal_slots(sim.spec)
    rest = sim.snapshot()
    out: list[_Push] = []
    with FrameRenderer(sim.model, sim.spec) as renderer:
        for block in blocks:
            sim.restore(rest)
            images: list[np.ndarray] = []
            labels: list[np.ndarray] = []
            truth: list[np.ndarray] = []
            last: SyntheticFrame | None = None
            with SteppedPush(sim, block, 0.0) as stepped:
                while stepped.end is None and len(images) < steps:
                    stepped.step(np.zeros(3))
                    last = renderer.render(sim.data)
                    images.append(last.image)
                    labels.append(last.labels)
                    pose = sim.block_pose(block)
                    truth.append(slots[block.index].to_layer(pose.position, pose.yaw))
                stepped.finish()
            if last is not None:
                out.append(_Push(block, images, labels, np.array(truth), last))
    sim.restore(rest)
    return out


def _thirds(errors: list[np.ndarray]) -> tuple[float, float, float, float]:
    parts: list[list[float]] = [[], [], []]
    for e in errors:
        for k, chunk in enumerate(np.array_split(e, 3)):
            parts[k].extend(chunk.tolist())
    start, middle, end = (float(np.median(p)) if p else float("nan") for p in parts)
    return start, middle, end, float(np.median(np.concatenate(errors)))


def bench_perception(
    seed: int = 0,
    *,
    pushes: int = 3,
    steps: int = 30,
    segmenters: Mapping[str, Segmenter] | None = None,
    synthetic: int = 8,
    hmm: HMMConfig | None = None,
    min_layer: int = 2,
) -> PerceptionBench:
    """Push ``pushes`` loose blocks (layer ``min_layer`` or higher) of tower ``seed`` for up to
    ``steps`` samples each and track them with each segmenter (default: the classical baseline) and
    with the ground-truth masks; score segmentation on those frames and on ``synthetic``
    randomised frames. Renders with OpenGL on the calling thread (set ``MUJOCO_GL`` first)."""
    segs: dict[str, Segmenter] = {"classical": ClassicalSegmenter()}
    if segmenters:
        segs.update(segmenters)
    hmm = hmm or HMMConfig()
    config = TrackerConfig(hmm=hmm)
    sim = TowerSim(TowerSpec.sample(seed))
    slots = nominal_slots(sim.spec)
    recorded = _record_pushes(sim, _loose_blocks(sim, pushes, min_layer), steps)
    synth = [f.patch() for f in synthetic_frames(synthetic, seed + 1, SyntheticConfig())] if synthetic else []
    figures: dict[str, TrackingFigures] = {}
    for name in [GROUND_TRUTH, *segs]:
        seg = segs.get(name)
        mm, deg, amm, adeg, times, ious = [], [], [], [], [], []
        for rec in recorded:
            camera = rec.camera_frame.camera
            tracker = PushTracker(camera, slots, rec.block, seg, config=config)
            for image, labels in zip(rec.images, rec.labels, strict=True):
                true_patch, _ = crop_patch(labels, camera, tracker.centre)
                t0 = time.perf_counter()
                if seg is None:
                    tracker.add_labels(true_patch)
                else:
                    patch, _ = crop_patch(image, camera, tracker.centre)
                    pred = seg.segment(patch)
                    tracker.add_labels(pred)
                times.append(time.perf_counter() - t0)
                if seg is not None:
                    ious.append(score_segmentation(pred, true_patch, _MIN_AREA).mean_iou)
            est, arg = tracker.states(), tracker.argmax_states()
            mm.append(1000 * np.linalg.norm(est[:, :2] - rec.truth[:, :2], axis=1))
            deg.append(np.degrees(np.abs(est[:, 2] - rec.truth[:, 2])))
            amm.append(1000 * np.linalg.norm(arg[:, :2] - rec.truth[:, :2], axis=1))
            adeg.append(np.degrees(np.abs(arg[:, 2] - rec.truth[:, 2])))
        s_mm, m_mm, e_mm, a_mm = _thirds(mm)
        s_deg, m_deg, e_deg, a_deg = _thirds(deg)
        synth_iou = (
            float(np.mean([score_segmentation(seg.segment(im), lab, _MIN_AREA).mean_iou for im, lab, _ in synth]))
            if seg is not None and synth
            else 1.0
        )
        figures[name] = TrackingFigures(
            start_mm=s_mm,
            middle_mm=m_mm,
            end_mm=e_mm,
            all_mm=a_mm,
            start_deg=s_deg,
            middle_deg=m_deg,
            end_deg=e_deg,
            all_deg=a_deg,
            argmax_all_mm=float(np.median(np.concatenate(amm))),
            argmax_all_deg=float(np.median(np.concatenate(adeg))),
            push_iou=float(np.mean(ious)) if ious else 1.0,
            synthetic_iou=synth_iou,
            ms_per_frame=1000 * float(np.median(times)),
        )
    return PerceptionBench(
        seed=seed,
        pushes=len(recorded),
        frames=sum(len(r.images) for r in recorded),
        blocks=tuple(str(r.block) for r in recorded),
        length_unit=hmm.length_unit,
        figures=figures,
    )
