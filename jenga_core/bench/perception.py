"""``jenga bench perception``: how well and how fast the perception tracks a pushed block.

Real pushes (:class:`~jenga_core.primitives.push.SteppedPush`, straight at the face centre) of the
loose blocks of a settled tower, a frame rendered from the rig camera every sample; each
segmenter's frames go through :class:`~jenga_core.perception.tracker.PushTracker` and the smoothed
poses are compared with the simulation's. ``ground truth`` is the tracker fed MuJoCo's own
instance masks: the template matching and HMM alone, an upper bound for any segmenter.

The tracker is given the fingertip at each frame, as robot sessions give it (the robot's own
pose); each segmenter's frames are tracked once more from the camera alone, to show what the
fingertip adds. A push is *lost* when the estimate ends over :data:`LOST_MM` from the block.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from jenga_core.perception.camera import crop_patch
from jenga_core.perception.classical import ClassicalSegmenter
from jenga_core.perception.hmm import HMMConfig
from jenga_core.perception.layout import Slot, layout_centre, nominal_slots
from jenga_core.perception.segment import Segmenter, score_segmentation
from jenga_core.perception.synthetic import FrameRenderer, SyntheticConfig, SyntheticFrame, synthetic_frames
from jenga_core.perception.tracker import PushTracker, TrackerConfig
from jenga_core.primitives.push import SteppedPush
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.tower import TowerSim

GROUND_TRUTH = "ground truth"
"""Name of the tracker run on MuJoCo's instance masks."""
LOST_MM = 5.0
"""A push whose last estimate is further than this (mm) from the block is counted as lost."""
_MIN_AREA = 30
"""True instances smaller than this (pixels) are left out of the IoU: slivers no segmenter can see."""
_LOOSE_LOAD = 1e-3
"""Blocks carrying less than this (newtons) from the layer above are loose: the bench pushes them."""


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
    lost_pushes: int = 0
    """Pushes whose last estimate is over :data:`LOST_MM` from the block."""
    worst_end_mm: float = 0.0
    """The largest error at the end of a push (mm)."""
    recoveries: int = 0
    """Frames whose candidates came from the tracker's recovery window."""
    camera_only_all_mm: float = 0.0
    """``all_mm`` of the same frames tracked without the fingertip."""
    camera_only_end_mm: float = 0.0
    camera_only_lost_pushes: int = 0
    camera_only_worst_end_mm: float = 0.0


@dataclass(frozen=True)
class PerceptionBench:
    """Figures of the perception on ``pushes`` pushes of tower ``seed`` (``frames`` frames in all)."""

    seed: int
    pushes: int
    frames: int
    blocks: tuple[str, ...]
    length_unit: float
    offsets_mm: tuple[float, ...] = (0.0,)
    """Contact locations pushed at (mm across the face from its centre), each block at each."""
    figures: dict[str, TrackingFigures] = field(default_factory=dict)


@dataclass
class _Push:
    block: BlockId
    images: list[np.ndarray]
    labels: list[np.ndarray]
    truth: np.ndarray  # (T, 3) layer-frame states
    fingers: np.ndarray  # (T, 3) fingertip centres, world frame
    camera_frame: SyntheticFrame


def _loose_blocks(sim: TowerSim, n: int, min_layer: int) -> list[BlockId]:
    loads = sim.block_loads()
    loose = [b for b in sim.spec.playable_blocks() if b.layer >= min_layer and loads[b.index] < _LOOSE_LOAD]
    return loose[:n]


def _record_pushes(sim: TowerSim, blocks: list[BlockId], steps: int, offsets: Sequence[float]) -> list[_Push]:
    slots = nominal_slots(sim.spec)
    rest = sim.snapshot()
    out: list[_Push] = []
    with FrameRenderer(sim.model, sim.spec) as renderer:
        for block in blocks:
            for w in offsets:
                sim.restore(rest)
                images: list[np.ndarray] = []
                labels: list[np.ndarray] = []
                truth: list[np.ndarray] = []
                fingers: list[np.ndarray] = []
                last: SyntheticFrame | None = None
                with SteppedPush(sim, block, w) as stepped:
                    while stepped.end is None and len(images) < steps:
                        stepped.step(np.array([0.0, w, 0.0]))
                        last = renderer.render(sim.data)
                        images.append(last.image)
                        labels.append(last.labels)
                        fingers.append(sim.finger_position().copy())
                        pose = sim.block_pose(block)
                        truth.append(slots[block.index].to_layer(pose.position, pose.yaw))
                    stepped.finish()
                if last is not None:
                    out.append(_Push(block, images, labels, np.array(truth), np.array(fingers), last))
    sim.restore(rest)
    return out


def _thirds(errors: list[np.ndarray]) -> tuple[float, float, float, float]:
    parts: list[list[float]] = [[], [], []]
    for e in errors:
        for k, chunk in enumerate(np.array_split(e, 3)):
            parts[k].extend(chunk.tolist())
    start, middle, end = (float(np.median(p)) if p else float("nan") for p in parts)
    return start, middle, end, float(np.median(np.concatenate(errors)))


def _track(
    rec: _Push, slots: list[Slot], frames: list[np.ndarray], config: TrackerConfig, radius: float | None
) -> tuple[PushTracker, list[float]]:
    """Track ``rec`` through its segmented patches ``frames``; the tracker and each frame's seconds."""
    tracker = PushTracker(rec.camera_frame.camera, slots, rec.block, config=config)
    times = []
    for labels, finger in zip(frames, rec.fingers, strict=True):
        t0 = time.perf_counter()
        tracker.add_labels(labels, None if radius is None else (finger, radius))
        times.append(time.perf_counter() - t0)
    return tracker, times


def _errors(tracker: PushTracker, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed and best-frame errors (mm and degrees), (T,) each."""
    est, arg = tracker.states(), tracker.argmax_states()
    return (
        1000 * np.linalg.norm(est[:, :2] - truth[:, :2], axis=1),
        np.degrees(np.abs(est[:, 2] - truth[:, 2])),
        1000 * np.linalg.norm(arg[:, :2] - truth[:, :2], axis=1),
        np.degrees(np.abs(arg[:, 2] - truth[:, 2])),
    )


def _segment(
    rec: _Push, seg: Segmenter | None, centre: np.ndarray
) -> tuple[list[np.ndarray], list[float], list[float]]:
    """The push's patches segmented by ``seg`` (MuJoCo's masks when None): labels, seconds and
    instance IoU against the masks, a frame each (no IoU for the masks themselves)."""
    camera = rec.camera_frame.camera
    frames: list[np.ndarray] = []
    seconds: list[float] = []
    ious: list[float] = []
    for image, labels in zip(rec.images, rec.labels, strict=True):
        true_patch, _ = crop_patch(labels, camera, centre)
        if seg is None:
            frames.append(true_patch)
            seconds.append(0.0)
            continue
        t0 = time.perf_counter()
        patch, _ = crop_patch(image, camera, centre)
        pred = seg.segment(patch)
        seconds.append(time.perf_counter() - t0)
        frames.append(pred)
        ious.append(score_segmentation(pred, true_patch, _MIN_AREA).mean_iou)
    return frames, seconds, ious


def _figures(
    seg: Segmenter | None,
    recorded: list[_Push],
    slots: list[Slot],
    config: TrackerConfig,
    *,
    radius: float,
    synth: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> TrackingFigures:
    """One segmenter's figures over the recorded pushes (see :class:`TrackingFigures`)."""
    mm: list[np.ndarray] = []
    deg: list[np.ndarray] = []
    amm: list[np.ndarray] = []
    adeg: list[np.ndarray] = []
    alone_mm: list[np.ndarray] = []
    times: list[float] = []
    ious: list[float] = []
    recoveries = 0
    for rec in recorded:
        frames, seg_times, push_ious = _segment(rec, seg, layout_centre(slots))
        ious.extend(push_ious)
        tracker, track_times = _track(rec, slots, frames, config, radius)
        times.extend(a + b for a, b in zip(seg_times, track_times, strict=True))
        recoveries += len(tracker.recoveries)
        e_mm, e_deg, a_mm, a_deg = _errors(tracker, rec.truth)
        mm.append(e_mm)
        deg.append(e_deg)
        amm.append(a_mm)
        adeg.append(a_deg)
        alone, _ = _track(rec, slots, frames, config, None)
        alone_mm.append(_errors(alone, rec.truth)[0])
    ends = [float(e[-1]) for e in mm]
    alone_ends = [float(e[-1]) for e in alone_mm]
    s_mm, m_mm, e_mm_, a_mm_ = _thirds(mm)
    s_deg, m_deg, e_deg_, a_deg_ = _thirds(deg)
    synth_iou = (
        float(np.mean([score_segmentation(seg.segment(im), lab, _MIN_AREA).mean_iou for im, lab, _ in synth]))
        if seg is not None and synth
        else 1.0
    )
    return TrackingFigures(
        start_mm=s_mm,
        middle_mm=m_mm,
        end_mm=e_mm_,
        all_mm=a_mm_,
        start_deg=s_deg,
        middle_deg=m_deg,
        end_deg=e_deg_,
        all_deg=a_deg_,
        argmax_all_mm=float(np.median(np.concatenate(amm))),
        argmax_all_deg=float(np.median(np.concatenate(adeg))),
        push_iou=float(np.mean(ious)) if ious else 1.0,
        synthetic_iou=synth_iou,
        ms_per_frame=1000 * float(np.median(times)),
        lost_pushes=sum(e > LOST_MM for e in ends),
        worst_end_mm=max(ends),
        recoveries=recoveries,
        camera_only_all_mm=float(np.median(np.concatenate(alone_mm))),
        camera_only_end_mm=_thirds(alone_mm)[2],
        camera_only_lost_pushes=sum(e > LOST_MM for e in alone_ends),
        camera_only_worst_end_mm=max(alone_ends),
    )


def bench_perception(
    seed: int = 0,
    *,
    pushes: int = 3,
    steps: int = 30,
    segmenters: Mapping[str, Segmenter] | None = None,
    synthetic: int = 8,
    hmm: HMMConfig | None = None,
    min_layer: int = 2,
    offsets: Sequence[float] = (0.0,),
) -> PerceptionBench:
    """Push ``pushes`` loose blocks (layer ``min_layer`` or higher) of tower ``seed`` for up to
    ``steps`` samples each, at each contact location of ``offsets`` (metres across the face), and
    track them with each segmenter (default: the classical baseline) and with the ground-truth
    masks, with the fingertip and from the camera alone; score segmentation on those frames and on
    ``synthetic`` randomised frames. Renders with OpenGL on the calling thread (set ``MUJOCO_GL``
    first)."""
    segs: dict[str, Segmenter] = {"classical": ClassicalSegmenter()}
    if segmenters:
        segs.update(segmenters)
    hmm = hmm or HMMConfig()
    config = TrackerConfig(hmm=hmm)
    sim = TowerSim(TowerSpec.sample(seed))
    radius = sim.finger.radius
    slots = nominal_slots(sim.spec)
    recorded = _record_pushes(sim, _loose_blocks(sim, pushes, min_layer), steps, offsets)
    synth = [f.patch() for f in synthetic_frames(synthetic, seed + 1, SyntheticConfig())] if synthetic else []
    figures = {
        name: _figures(segs.get(name), recorded, slots, config, radius=radius, synth=synth)
        for name in [GROUND_TRUTH, *segs]
    }
    return PerceptionBench(
        seed=seed,
        pushes=len(recorded),
        frames=sum(len(r.images) for r in recorded),
        blocks=tuple(str(r.block) for r in recorded),
        length_unit=hmm.length_unit,
        offsets_mm=tuple(1000 * w for w in offsets),
        figures=figures,
    )
