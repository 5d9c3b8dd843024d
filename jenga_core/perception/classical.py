"""A classical segmentation baseline (no learning): a colour model of wood for the tower, colour
edges between faces, and a marker watershed.

From the rig camera each block shows about one face, evenly lit and evenly coloured (end faces
on one side of the tower, side faces on the other), and neighbouring blocks differ in shade or
in how their face is lit. So: the tower is the wood-coloured region (HSV box) connected to the
patch's centre column; the faces are the connected regions of that mask between strong colour
gradients (Sobel on log RGB: a shade step is a ratio, alike in light and shadow), grown back
over the edges by a watershed. Blocks whose faces meet with the same colour and lighting merge;
that is this baseline's main failure.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

MAX_HUE = 180
"""Top of OpenCV's 8-bit hue scale (degrees halved: 180 is a full turn)."""
_OUTSIDE = 2
"""Label the hole filling floods the patch's outside with (the mask itself is 0 and 1)."""


@dataclass(frozen=True)
class ClassicalConfig:
    """Thresholds of :class:`ClassicalSegmenter` (OpenCV HSV: hue 0-180, saturation/value 0-255;
    gradient in log colour per pixel; areas in pixels), tuned on synthetic frames."""

    hue: tuple[int, int] = (2, 32)
    min_saturation: int = 50
    min_value: int = 18
    edge_threshold: float = 0.04
    """Log-colour gradient (per pixel) above which a pixel is an edge between faces."""
    log_offset: float = 10.0
    blur: int = 3
    min_area: int = 25
    marker_erode: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.hue[0] <= self.hue[1] <= MAX_HUE:
            raise ValueError(f"hue must be a range in [0, {MAX_HUE}], got {self.hue}")
        if self.edge_threshold <= 0 or self.min_area < 1 or self.blur < 1 or self.blur % 2 == 0:
            raise ValueError("edge_threshold > 0, min_area >= 1 and an odd blur >= 1 are required")


class ClassicalSegmenter:
    """The OpenCV baseline :class:`~jenga_core.perception.segment.Segmenter`. Stateless; thread-safe."""

    def __init__(self, config: ClassicalConfig | None = None) -> None:
        self.config = config or ClassicalConfig()

    def foreground(self, patch: np.ndarray) -> np.ndarray:
        """The tower's pixels (h, w) bool: wood-coloured, connected to the patch's centre column."""
        cfg = self.config
        hsv = cv2.cvtColor(patch, cv2.COLOR_RGB2HSV)
        h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
        wood = (h >= cfg.hue[0]) & (h <= cfg.hue[1]) & (s >= cfg.min_saturation) & (v >= cfg.min_value)
        wood_u8 = cv2.morphologyEx(wood.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, comp = cv2.connectedComponents(wood_u8, connectivity=4)
        if n <= 1:
            return np.zeros(patch.shape[:2], bool)
        centre = comp[:, comp.shape[1] // 2 - 20 : comp.shape[1] // 2 + 20]
        keep = np.unique(centre[centre > 0])
        mask = np.isin(comp, keep).astype(np.uint8)
        mask = np.asarray(cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)), dtype=np.uint8)
        # Fill holes: what the outside cannot reach from the border is tower.
        outside = np.pad(1 - mask, 1, constant_values=1)
        flood = np.zeros((outside.shape[0] + 2, outside.shape[1] + 2), np.uint8)
        cv2.floodFill(outside, flood, (0, 0), _OUTSIDE)
        return (outside[1:-1, 1:-1] != _OUTSIDE) | mask.astype(bool)

    def segment(self, patch: np.ndarray) -> np.ndarray:
        """Instance labels (h, w) int32 of a patch (h, w, 3) uint8 RGB: 0 background, 1..n faces."""
        cfg = self.config
        fg = self.foreground(patch)
        if not fg.any():
            return np.zeros(patch.shape[:2], np.int32)
        smooth = cv2.GaussianBlur(patch, (cfg.blur, cfg.blur), 0) if cfg.blur > 1 else patch
        # Log colour: a shade step between blocks is a ratio, the same in light and shadow.
        logc = np.log(smooth.astype(np.float32) + cfg.log_offset)
        grad = np.zeros(patch.shape[:2], np.float32)
        for c in range(3):
            gx = cv2.Sobel(logc[..., c], cv2.CV_32F, 1, 0, ksize=3)
            gy = cv2.Sobel(logc[..., c], cv2.CV_32F, 0, 1, ksize=3)
            grad = np.maximum(grad, np.sqrt(gx * gx + gy * gy) / 4.0)
        interior = (fg & (grad < cfg.edge_threshold)).astype(np.uint8)
        if cfg.marker_erode:
            kernel = np.ones((2 * cfg.marker_erode + 1,) * 2, np.uint8)
            interior = np.asarray(cv2.erode(interior, kernel), dtype=np.uint8)
        n, markers, stats, _ = cv2.connectedComponentsWithStats(interior, connectivity=4)
        small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < cfg.min_area)
        markers[np.isin(markers, small)] = 0
        markers = markers.astype(np.int32)
        markers[~fg] = -1  # background marker: never flooded into the tower
        bg_label = n + 1
        markers[markers == -1] = bg_label
        grad_img = cv2.cvtColor(np.clip(grad * 1000, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        cv2.watershed(grad_img, markers)
        markers[(markers == bg_label) | (markers < 0) | ~fg] = 0
        _, relabelled = np.unique(markers, return_inverse=True)
        return relabelled.reshape(markers.shape).astype(np.int32)
