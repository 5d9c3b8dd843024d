"""Where world points land in a MuJoCo camera's image (pinhole projection, no distortion).

For checking the emulated rig's images against its ground truth. A MuJoCo camera looks along
the -z axis of its frame with +y up; its frame is ``data.cam_xpos`` / ``data.cam_xmat`` (world
frame, valid after ``mj_forward`` or a step) and ``model.cam_fovy`` its vertical field of view
in degrees. Pixel coordinates ``(u, v)``: u to the right, v down, pixel ``(row i, column j)``
covering ``[j, j + 1) x [i, i + 1)``, so its centre is at ``(j + 0.5, i + 0.5)``.
"""

from __future__ import annotations

import mujoco
import numpy as np


def project_points(
    model: mujoco.MjModel, data: mujoco.MjData, camera: str, points: np.ndarray, *, width: int, height: int
) -> np.ndarray:
    """Pixel coordinates (n, 2) ``(u, v)`` of world points ``points`` (n, 3), metres, seen by
    the named camera in a ``width`` x ``height`` image; NaN for points behind the camera."""
    cam = model.camera(camera).id
    pos = data.cam_xpos[cam]
    rot = data.cam_xmat[cam].reshape(3, 3)  # columns: the camera's x, y, z axes in the world
    local = (np.atleast_2d(np.asarray(points, dtype=float)) - pos) @ rot
    focal = (height / 2) / np.tan(np.deg2rad(float(model.cam_fovy[cam])) / 2)
    depth = -local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = width / 2 + focal * local[:, 0] / depth
        v = height / 2 - focal * local[:, 1] / depth
    out = np.stack([u, v], axis=1)
    out[depth <= 0] = np.nan
    return out
