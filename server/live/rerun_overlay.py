"""The robot camera's image as rerun shows it: the segmenter's instances blended over the patch
and the tracked block outlined, compressed as a JPEG.

Images are in the camera's pixel frame: rows top to bottom, columns left to right, RGB channel
order (OpenCV's BGR only inside :func:`overlay_jpeg`, where the encoder wants it).
"""

from __future__ import annotations

import cv2
import numpy as np

RGB_NDIM = 3
"""An RGB image's number of axes: (h, w, channel)."""
RGB_CHANNELS = 3
"""An RGB image's channels: red, green, blue."""
ALPHA = 0.45
"""How much of an instance's colour is blended over the camera pixel (0: none, 1: all)."""
HUE_STEP = 47
"""Hue steps between consecutive instances, OpenCV hue units (0..179, 2 degrees each):
coprime to 180, so the first 180 instances get distinct hues, neighbours far apart."""
HUE_RANGE = 180
"""OpenCV's hue range for 8-bit images (0..179)."""
SATURATION = 200
"""The instance colours' saturation, 0..255."""
VALUE = 255
"""The instance colours' value (brightness), 0..255."""
OUTLINE_RGB = (255, 0, 0)
"""The tracked block's outline colour: red."""
OUTLINE_PX = 2
"""The tracked block's outline thickness, pixels."""
JPEG_QUALITY = 85
"""The overlay's JPEG quality, 0..100: a 280x280 overlay (235 kB raw) is sent as tens of kB,
its instance edges still legible."""


def _label_colours(n: int) -> np.ndarray:
    """(n + 1, 3) uint8 RGB: black for the background (0), then well-spread hues per instance."""
    hues = (np.arange(n + 1) * HUE_STEP) % HUE_RANGE
    hsv = np.stack([hues, np.full(n + 1, SATURATION), np.full(n + 1, VALUE)], axis=1).astype(np.uint8)[None]
    rgb = np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB), dtype=np.uint8)[0]
    rgb[0] = 0
    return rgb


def camera_overlay(patch: np.ndarray, labels: np.ndarray, tracked: np.ndarray, alpha: float = ALPHA) -> np.ndarray:
    """The camera patch (h, w, 3) uint8 RGB with the instance ``labels`` (h, w) int blended over it
    (``alpha`` of a colour per instance, the background, label 0, left as it is) and the outline
    of the ``tracked`` silhouette (h, w) bool drawn in red, 2 pixels: (h, w, 3) uint8 RGB.

    Raises ValueError when the three shapes do not agree.
    """
    image = np.asarray(patch, dtype=np.uint8)
    lab = np.asarray(labels).astype(np.int64)
    if (
        image.ndim != RGB_NDIM
        or image.shape[2] != RGB_CHANNELS
        or lab.shape != image.shape[:2]
        or np.shape(tracked) != lab.shape
    ):
        raise ValueError(f"camera_overlay needs (h, w, 3), (h, w), (h, w); got {image.shape}, {lab.shape}")
    colours = _label_colours(int(max(lab.max(initial=0), 0)))[np.clip(lab, 0, None)]
    blended = image.astype(np.float32)
    fg = lab > 0
    blended[fg] = (1 - alpha) * blended[fg] + alpha * colours[fg]
    out = np.ascontiguousarray(np.clip(blended, 0, 255).astype(np.uint8))
    contours, _ = cv2.findContours(np.asarray(tracked, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, OUTLINE_RGB, OUTLINE_PX)
    return out


def overlay_jpeg(patch: np.ndarray, labels: np.ndarray, tracked: np.ndarray) -> bytes:
    """:func:`camera_overlay` of the three, encoded as a JPEG at :data:`JPEG_QUALITY`: the image
    is sent to rerun compressed, so a robot game's recording stays small.

    Raises ValueError when the shapes do not agree or the encoder fails.
    """
    overlay = camera_overlay(patch, labels, tracked)
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(overlay, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("the camera overlay could not be encoded as JPEG")
    return bytes(jpeg.tobytes())
