"""The camera overlay: instances tinted a colour each over the patch, the background untouched,
the tracked block outlined in red; compressed as a JPEG of the same image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from server.live.rerun_overlay import camera_overlay, overlay_jpeg


def scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A grey (40, 40, 3) patch, two instances (labels 1 and 2) and the second one tracked."""
    patch = np.full((40, 40, 3), 100, np.uint8)
    labels = np.zeros((40, 40), np.int32)
    labels[5:15, 5:35] = 1
    labels[20:30, 5:35] = 2
    tracked = np.zeros((40, 40), bool)
    tracked[20:30, 5:35] = True
    return patch, labels, tracked


def test_the_camera_overlay_colours_instances_and_outlines_the_tracked_block() -> None:
    patch, labels, tracked = scene()
    out = camera_overlay(patch, labels, tracked)
    assert out.shape == (40, 40, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[35, 35], patch[35, 35])  # background untouched
    assert not np.array_equal(out[10, 20], patch[10, 20])  # an instance is tinted
    assert not np.array_equal(out[10, 20], out[25, 15])  # another instance, another colour
    assert tuple(out[20, 20]) == (255, 0, 0)  # the tracked block's outline is red
    with pytest.raises(ValueError, match="camera_overlay"):
        camera_overlay(patch, labels[:10], tracked)
    with pytest.raises(ValueError, match="camera_overlay"):
        camera_overlay(patch[..., :2], labels, tracked)


def test_the_jpeg_is_the_overlay_in_rgb_order() -> None:
    patch, labels, tracked = scene()
    jpeg = overlay_jpeg(patch, labels, tracked)
    assert jpeg[:2] == b"\xff\xd8"  # a JPEG's start-of-image marker
    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert bgr is not None, "the bytes decode as an image"
    decoded = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    expected = camera_overlay(patch, labels, tracked)
    assert decoded.shape == expected.shape
    error = np.abs(decoded.astype(int) - expected.astype(int)).mean()
    swapped = np.abs(decoded.astype(int) - expected[..., ::-1].astype(int)).mean()
    assert error < swapped  # lossy, but closer to the overlay than to its channels reversed
    assert decoded[21, 20, 0] > decoded[21, 20, 2]  # the outline stays red, not blue
