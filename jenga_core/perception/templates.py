"""Block templates: the silhouette a block would have in the image at a state, and how well it
explains an observed segment (the supplement's observation model).

A template is the cuboid's 8 corners projected by the camera and filled as their convex hull
(``cv2.fillConvexPoly``: no OpenGL), less the pixels hidden by the blocks in front of it (the
*occluder mask*: its camera-side neighbours in the layer and the layers above, at their nominal
slots). States are layer-frame ``(x, y, theta)`` of the block's :class:`~jenga_core.perception.layout.Slot`
(metres, radians); masks live in patch pixels (a patch at ``offset`` in the camera's image).

The score (supplement, "Perception - Temporal Smoothing")::

    log P(m | s) = 2 IoU_seg + IoU_box - 5 C

with IoU_seg the IoU of the observed segment ``m`` and the template of ``s``, IoU_box the IoU of
their bounding boxes and C the symmetric chamfer distance between their boundary pixels (the mean
of the two directed means). The paper gives no unit for C; here C is in units of the block's width
as seen at its slot (``focal * width / depth`` pixels, about 25 px for the rig camera), so a
template one pixel off everywhere costs about 5/25 = 0.2.
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from jenga_core.perception.camera import Camera
from jenga_core.perception.layout import Slot, cuboid_corners

_SHIFT = 4
"""Sub-pixel bits of the polygon vertices given to OpenCV."""
EMPTY_CHAMFER = 1.0
"""Chamfer (block widths) charged when a template or the segment is empty."""
_KERNEL = np.ones((3, 3), np.uint8)


def project_hulls(camera: Camera, slot: Slot, states: np.ndarray, offset: np.ndarray) -> list[np.ndarray]:
    """Convex hulls (k_i, 2) float32 in patch pixels of the block of ``slot`` at states (n, 3)."""
    centres, yaws = slot.to_world(states)
    corners = cuboid_corners(centres, yaws, slot.dims)  # (n, 8, 3)
    uv = camera.project(corners.reshape(-1, 3)).reshape(-1, 8, 2) - np.asarray(offset, dtype=float)
    return [cv2.convexHull(c.astype(np.float32)).reshape(-1, 2) for c in uv]


def _fill(mask: np.ndarray, hull: np.ndarray, origin: tuple[int, int] = (0, 0)) -> None:
    pts = np.round((hull - np.asarray(origin, dtype=np.float32)) * (1 << _SHIFT)).astype(np.int32)
    cv2.fillConvexPoly(mask, pts, 1, lineType=cv2.LINE_8, shift=_SHIFT)


def occluder_mask(
    camera: Camera,
    slots: list[Slot],
    slot: Slot,
    offset: np.ndarray,
    shape: tuple[int, int],
    *,
    absent: Iterable[int] = (),
) -> np.ndarray:
    """Pixels (h, w) bool where blocks in front of ``slot``'s block hide it: the blocks of its layer
    nearer the camera and every block of the layers above (the camera looks down on the tower), at
    their nominal slots. ``absent``: indices of blocks no longer in the tower."""
    gone = set(absent)
    depth = camera.depth(slot.position[None])[0]
    mask = np.zeros(shape, np.uint8)
    for other in slots:
        if other.block == slot.block or other.block.index in gone:
            continue
        same_layer_front = other.block.layer == slot.block.layer and camera.depth(other.position[None])[0] < depth
        if same_layer_front or other.block.layer > slot.block.layer:
            _fill(mask, project_hulls(camera, other, np.zeros((1, 3)), offset)[0])
    return mask.astype(bool)


def pixel_scale(camera: Camera, slot: Slot) -> float:
    """The block's width as seen at its slot, pixels: the unit of the chamfer distance."""
    return camera.focal * slot.dims.width / float(camera.depth(slot.position[None])[0])


def template_mask(
    camera: Camera,
    slot: Slot,
    state: np.ndarray,
    offset: np.ndarray,
    shape: tuple[int, int],
    *,
    occluder: np.ndarray | None = None,
) -> np.ndarray:
    """The visible silhouette (h, w) bool of the block at ``state`` (3,) in a patch of ``shape``."""
    mask = np.zeros(shape, np.uint8)
    _fill(mask, project_hulls(camera, slot, np.asarray(state, dtype=float)[None], offset)[0])
    out = mask.astype(bool)
    return out & ~occluder if occluder is not None else out


def _boundary(mask: np.ndarray) -> np.ndarray:
    return mask & ~cv2.erode(mask.astype(np.uint8), _KERNEL, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def _distance_to(boundary: np.ndarray) -> np.ndarray:
    return cv2.distanceTransform((~boundary).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _bbox(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    rows, cols = np.any(mask, axis=1), np.any(mask, axis=0)
    if not rows.any():
        return None
    r0, r1 = int(np.argmax(rows)), len(rows) - int(np.argmax(rows[::-1]))
    c0, c1 = int(np.argmax(cols)), len(cols) - int(np.argmax(cols[::-1]))
    return r0, r1, c0, c1


def _box_iou(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> float:
    ih = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    iw = max(0, min(a[3], b[3]) - max(a[2], b[2]))
    inter = ih * iw
    union = (a[1] - a[0]) * (a[3] - a[2]) + (b[1] - b[0]) * (b[3] - b[2]) - inter
    return inter / union if union > 0 else 0.0


def observation_score(observed: np.ndarray, template: np.ndarray, scale: float) -> float:
    """``log P(m|s) = 2 IoU_seg + IoU_box - 5 C`` of two masks (h, w) bool; C in units of ``scale``
    pixels (see the module docstring). An empty mask scores ``-5 EMPTY_CHAMFER``."""
    _, _, score = _score_masks(observed, _boundary(observed), None, template, scale)
    return score


def _score_masks(
    observed: np.ndarray,
    obs_boundary: np.ndarray,
    obs_distance: np.ndarray | None,
    template: np.ndarray,
    scale: float,
) -> tuple[float, float, float]:
    """(IoU_seg, C, score) of a template against an observed mask (one region of interest)."""
    box_t, box_m = _bbox(template), _bbox(observed)
    if box_t is None or box_m is None:
        return 0.0, EMPTY_CHAMFER, -5.0 * EMPTY_CHAMFER
    inter = np.count_nonzero(observed & template)
    iou = inter / (np.count_nonzero(observed) + np.count_nonzero(template) - inter)
    t_boundary = _boundary(template)
    if obs_distance is None:
        obs_distance = _distance_to(obs_boundary)
    d_tm = float(obs_distance[t_boundary].mean())
    d_mt = float(_distance_to(t_boundary)[obs_boundary].mean())
    chamfer = 0.5 * (d_tm + d_mt) / scale
    return iou, chamfer, 2.0 * iou + _box_iou(box_t, box_m) - 5.0 * chamfer


class BlockTemplate:
    """Scores states of one block against observed segments in patches of one camera.

    ``slot``: the block's slot; ``camera`` and ``offset`` (2,): the patch's camera and top-left
    pixel; ``shape``: the patch's (h, w); ``occluder``: (h, w) bool pixels hidden by blocks in front
    (:func:`occluder_mask`), or None. Scoring works in the region of interest around the segment
    and the candidates, so its cost is that of the block's size, not the patch's.
    """

    def __init__(
        self,
        slot: Slot,
        camera: Camera,
        offset: np.ndarray,
        shape: tuple[int, int],
        occluder: np.ndarray | None = None,
    ) -> None:
        self.slot = slot
        self.camera = camera
        self.offset = np.asarray(offset, dtype=np.int64)
        self.shape = shape
        self.occluder = occluder if occluder is not None else np.zeros(shape, bool)
        self.scale = pixel_scale(camera, slot)

    def mask(self, state: np.ndarray) -> np.ndarray:
        """The visible silhouette (h, w) bool at ``state`` (3,)."""
        return template_mask(self.camera, self.slot, state, self.offset, self.shape, occluder=self.occluder)

    def score(self, observed: np.ndarray, states: np.ndarray) -> np.ndarray:
        """``log P(m|s)`` (n,) of the observed segment ``observed`` (h, w) bool for states (n, 3)."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        hulls = project_hulls(self.camera, self.slot, states, self.offset)
        h, w = self.shape
        box = _bbox(observed)
        lo = np.min([hl.min(axis=0) for hl in hulls], axis=0)
        hi = np.max([hl.max(axis=0) for hl in hulls], axis=0)
        if box is not None:
            lo = np.minimum(lo, [box[2], box[0]])
            hi = np.maximum(hi, [box[3], box[1]])
        c0, r0 = (max(0, int(np.floor(v)) - 2) for v in lo)
        c1, r1 = (min(lim, int(np.ceil(v)) + 3) for v, lim in zip(hi, (w, h), strict=True))
        if c1 <= c0 or r1 <= r0:
            return np.full(len(states), -5.0 * EMPTY_CHAMFER)
        obs = observed[r0:r1, c0:c1]
        visible = ~self.occluder[r0:r1, c0:c1]
        obs_boundary = _boundary(obs)
        obs_distance = _distance_to(obs_boundary)
        out = np.empty(len(states))
        buf = np.zeros((r1 - r0, c1 - c0), np.uint8)
        for i, hull in enumerate(hulls):
            buf[:] = 0
            _fill(buf, hull, (c0, r0))
            out[i] = _score_masks(obs, obs_boundary, obs_distance, buf.astype(bool) & visible, self.scale)[2]
        return out
