"""A pinhole camera matching a named MuJoCo camera, and the paper's 280x280 patch around the tower.

Frames: MuJoCo cameras look along their frame's -z axis with +y up and +x right. Pixels: ``u``
to the right, ``v`` down, the centre of pixel ``(row, col)`` at ``(u, v) = (col, row)`` (the
convention of OpenCV's drawing functions, so projected points can be filled directly).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from jenga_core.sim.tower import TowerSim

PATCH_SIZE = 280
"""Side of the square patch around the tower, pixels (the paper's)."""


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera without distortion.

    ``position`` (3,) metres and ``rotation`` (3, 3) are the camera's pose in the world frame:
    the columns of ``rotation`` are the camera's x (right), y (up) and z (backwards) axes in
    world coordinates (MuJoCo's ``data.cam_xmat``). ``fovy`` is the vertical field of view in
    radians; square pixels.
    """

    width: int
    height: int
    fovy: float
    position: np.ndarray
    rotation: np.ndarray

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fovy < np.pi:
            raise ValueError(f"fovy must be in (0, pi) radians, got {self.fovy}")
        if np.shape(self.position) != (3,) or np.shape(self.rotation) != (3, 3):
            raise ValueError("position must have shape (3,) and rotation (3, 3)")

    @property
    def focal(self) -> float:
        """Focal length, pixels."""
        return 0.5 * self.height / float(np.tan(0.5 * self.fovy))

    @property
    def intrinsics(self) -> np.ndarray:
        """The 3x3 matrix K mapping camera-frame rays (x right, y down, z forwards) to pixels."""
        f = self.focal
        return np.array([[f, 0.0, 0.5 * self.width - 0.5], [0.0, f, 0.5 * self.height - 0.5], [0.0, 0.0, 1.0]])

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (n, 3), metres -> camera-frame points (n, 3) (x right, y up, z backwards)."""
        return (np.asarray(points, dtype=float) - self.position) @ self.rotation

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Distance in front of the camera along its viewing axis of world points (n, 3), metres (n,)."""
        return -self.to_camera(points)[:, 2]

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (n, 3), metres -> pixels (n, 2) as ``(u, v)``, float64.

        Points must lie in front of the camera (positive :meth:`depth`); others give meaningless
        pixels.
        """
        pc = self.to_camera(np.atleast_2d(points))
        z = -pc[:, 2]
        f = self.focal
        u = 0.5 * self.width - 0.5 + f * pc[:, 0] / z
        v = 0.5 * self.height - 0.5 - f * pc[:, 1] / z
        return np.stack([u, v], axis=1)

    @staticmethod
    def from_mujoco(
        model: mujoco.MjModel, data: mujoco.MjData, name: str = "rig", width: int = 640, height: int = 480
    ) -> Camera:
        """The camera ``name`` of a model, posed as in ``data`` (after ``mj_forward`` or ``mj_camlight``)."""
        cam = model.camera(name)
        return Camera(
            width=width,
            height=height,
            fovy=float(np.deg2rad(model.cam_fovy[cam.id])),
            position=data.cam_xpos[cam.id].copy(),
            rotation=data.cam_xmat[cam.id].reshape(3, 3).copy(),
        )

    @staticmethod
    def from_sim(sim: TowerSim, name: str = "rig", width: int = 640, height: int = 480) -> Camera:
        """The named camera of a :class:`TowerSim` (``rig`` is the paper's) at an image size."""
        return Camera.from_mujoco(sim.model, sim.data, name, width, height)


def patch_offset(camera: Camera, centre_world: np.ndarray, size: int = PATCH_SIZE) -> np.ndarray:
    """Top-left pixel ``(u0, v0)`` (2,) int64 of the ``size`` patch centred on ``centre_world``'s projection."""
    uv = camera.project(np.asarray(centre_world, dtype=float).reshape(1, 3))[0]
    return np.round(uv - 0.5 * (size - 1)).astype(np.int64)


def crop_patch(
    image: np.ndarray, camera: Camera, centre_world: np.ndarray, size: int = PATCH_SIZE
) -> tuple[np.ndarray, np.ndarray]:
    """The ``size`` x ``size`` patch of ``image`` centred on the projection of ``centre_world``.

    ``image`` is (H, W, C) or (H, W) of any dtype; ``centre_world`` (3,) metres, world frame (the
    tower's axis at mid-height puts the tower at the centre, as in the paper). Returns the patch
    (size, size, C) (or (size, size)), zero where it leaves the image, and its offset ``(u0, v0)``
    (2,) int64: patch pixel ``(u, v)`` is image pixel ``(u + u0, v + v0)``.
    """
    if size <= 0:
        raise ValueError(f"patch size must be positive, got {size}")
    u0, v0 = (int(c) for c in patch_offset(camera, centre_world, size))
    h, w = image.shape[:2]
    patch = np.zeros((size, size, *image.shape[2:]), dtype=image.dtype)
    su0, sv0 = max(u0, 0), max(v0, 0)
    su1, sv1 = min(u0 + size, w), min(v0 + size, h)
    if su1 > su0 and sv1 > sv0:
        patch[sv0 - v0 : sv1 - v0, su0 - u0 : su1 - u0] = image[sv0:sv1, su0:su1]
    return patch, np.array([u0, v0], dtype=np.int64)
