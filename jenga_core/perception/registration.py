"""Direct image registration of 3D points against a camera frame, under planar rigid motions.

The machinery of :class:`~jenga_core.perception.perturbation.PerturbationEstimator` (its module
docstring gives the method): :func:`cast_rays` casts a frame's pixels into a set of boxes to give
each its 3D point and owner; :class:`Levels` band-passes the frame's region at each scale and
samples the *templates* (the grey levels of those points in the reference frame), kept as
:class:`Points`; :func:`align` moves groups of points (the blocks, or the whole tower as one
group) rigidly in the table plane, ``xi = (dx, dy, dyaw)`` about each group's centre, by
Gauss-Newton on the residual between the template and the frame sampled where each point projects
after its motion, with robust weights and a Gaussian prior (:class:`Linearised` forms the normal
equations of every group at once, as sums over its points).

Frames: world frame (z up), metres, radians. Pixels ``(u, v)`` as :mod:`jenga_core.perception.camera`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from jenga_core.perception.camera import Camera
from jenga_core.perception.layout import Slot, cuboid_corners
from jenga_core.sim.images import RGB_CHANNELS, RGB_NDIM


@dataclass(eq=False)
class Points:
    """The templates' points, all blocks together (n,): the owning block (n,) int64, the 3D point
    (n, 3) metres world frame, the reference pixel (n, 2) ``(u, v)``, and per image scale the
    template grey level (n,) float32 of the blurred reference frame (the frame the block was
    referenced in)."""

    block: np.ndarray
    world: np.ndarray
    pixel: np.ndarray
    template: dict[float, np.ndarray]
    gradient: dict[float, np.ndarray]
    min_gradient: float
    levels: dict[tuple[float, bool], np.ndarray] = field(default_factory=dict)

    def on_level(self, scale: float, edges: bool = True) -> np.ndarray:
        """Indices of the points used at ``scale`` (cached): one pixel in ``1 / scale`` each way and,
        with ``edges``, only those where the template's gradient reaches ``min_gradient`` (elsewhere
        a face is flat and a small motion changes nothing)."""
        key = (scale, edges)
        if key not in self.levels:
            stride = max(round(1.0 / scale), 1)
            ui, vi = self.pixel[:, 0].astype(np.int64), self.pixel[:, 1].astype(np.int64)
            on = (ui % stride == 0) & (vi % stride == 0)
            if edges:
                on &= self.gradient[scale] >= self.min_gradient
            self.levels[key] = np.flatnonzero(on)
        return self.levels[key]


def gray_frame(image: np.ndarray, camera: Camera) -> np.ndarray:
    """A camera frame as (H, W) float32 grey levels; a clear ValueError on the wrong shape."""
    img = np.asarray(image)
    if img.ndim == RGB_NDIM and img.shape[2] == RGB_CHANNELS:
        shape_ok = img.shape[:2] == (camera.height, camera.width)
    else:
        shape_ok = img.shape == (camera.height, camera.width)
    if not shape_ok:
        raise ValueError(
            f"a frame must be ({camera.height}, {camera.width}, 3) RGB or ({camera.height}, {camera.width}) grey, "
            f"the camera's size; got {img.shape}"
        )
    if img.dtype != np.uint8:
        raise ValueError(f"a frame must be uint8, got {img.dtype}")
    if img.ndim == RGB_NDIM:
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), dtype=np.float32)
    return img.astype(np.float32)


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def cast_rays(camera: Camera, pixels: np.ndarray, slots: list[Slot | None]) -> tuple[np.ndarray, np.ndarray]:
    """Which box each pixel's ray hits first, and where.

    ``pixels`` (n, 2) ``(u, v)``; ``slots`` the boxes (None: no box). Returns the index (n,) int64 of
    the nearest box hit (-1: none) and the hit points (n, 3), metres world frame (NaN where none).
    """
    pix = np.asarray(pixels, dtype=float)
    f = camera.focal
    cx, cy = 0.5 * camera.width - 0.5, 0.5 * camera.height - 0.5
    rays_cam = np.stack([(pix[:, 0] - cx) / f, -(pix[:, 1] - cy) / f, -np.ones(len(pix))], axis=1)
    rays = rays_cam @ camera.rotation.T  # (n, 3) world directions
    best_t = np.full(len(pix), np.inf)
    best = np.full(len(pix), -1, dtype=np.int64)
    for k, slot in enumerate(slots):
        if slot is None:
            continue
        # only the pixels inside the box's projected bounding rectangle can hit it
        uv = camera.project(cuboid_corners(slot.position[None, :], np.array([slot.yaw]), slot.dims)[0])
        lo, hi = uv.min(axis=0) - 1.0, uv.max(axis=0) + 1.0
        near = np.flatnonzero(np.all((pix >= lo) & (pix <= hi), axis=1))
        if len(near) == 0:
            continue
        rot = yaw_matrix(slot.yaw)
        origin = (camera.position - slot.position) @ rot  # box frame
        d = rays[near] @ rot
        half = 0.5 * np.array([slot.dims.length, slot.dims.width, slot.dims.height])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-half - origin) / d
            t2 = (half - origin) / d
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (t_near <= t_far) & (t_near > 0) & (t_near < best_t[near])
        best_t[near[hit]] = t_near[hit]
        best[near[hit]] = k
    points = camera.position + rays * np.where(best >= 0, best_t, np.nan)[:, None]
    return best, points


@dataclass(frozen=True)
class Levels:
    """A frame's image region at each scale of the alignment: ``roi`` ``(u0, v0, u1, v1)``
    (exclusive ends, camera pixels), ``scales`` the image scales (1.0: full resolution), each
    level's image blurred by ``blur_sigma`` less its blur by ``highpass_sigma`` (0: none), both in
    pixels of that level (see :class:`~jenga_core.perception.perturbation.PerturbationConfig`)."""

    roi: tuple[int, int, int, int]
    scales: tuple[float, ...]
    blur_sigma: float
    highpass_sigma: float

    def images(self, gray: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The region of ``gray`` at ``scale``, blurred (float32), and its gradients per level pixel."""
        x0, y0, x1, y1 = self.roi
        crop = gray[y0:y1, x0:x1]
        if scale != 1.0:
            size = (max(round(crop.shape[1] * scale), 1), max(round(crop.shape[0] * scale), 1))
            crop = cv2.resize(crop, size, interpolation=cv2.INTER_AREA)
        img = cv2.GaussianBlur(crop, (0, 0), self.blur_sigma)
        if self.highpass_sigma > 0:
            img = img - cv2.GaussianBlur(crop, (0, 0), self.highpass_sigma)
        gx = cv2.Scharr(img, cv2.CV_32F, 1, 0, scale=1.0 / 32.0)
        gy = cv2.Scharr(img, cv2.CV_32F, 0, 1, scale=1.0 / 32.0)
        return img, gx, gy

    def maps(self, u: np.ndarray, v: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """Image pixels ``u``, ``v`` (n,) -> a level's region coordinates as float32 maps (1, n)."""
        x0, y0 = self.roi[:2]
        mu = ((u - x0 + 0.5) * scale - 0.5).astype(np.float32)[None, :]
        mv = ((v - y0 + 0.5) * scale - 0.5).astype(np.float32)[None, :]
        return mu, mv

    def templates(
        self, gray: np.ndarray, pixels: np.ndarray
    ) -> tuple[dict[float, np.ndarray], dict[float, np.ndarray]]:
        """Per scale, the band-passed grey levels (n,) float32 of ``gray`` at ``pixels`` (n, 2) and
        their gradient magnitudes (n,) (grey levels per level pixel)."""
        values, gradients = {}, {}
        if len(pixels) == 0:  # e.g. a block laid where the camera cannot see it
            empty = np.zeros(0, dtype=np.float32)
            return dict.fromkeys(self.scales, empty), dict.fromkeys(self.scales, empty)
        for scale in self.scales:
            img, gx, gy = self.images(gray, scale)
            mu, mv = self.maps(pixels[:, 0], pixels[:, 1], scale)
            values[scale] = np.asarray(cv2.remap(img, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0])
            gu = cv2.remap(gx, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
            gv = cv2.remap(gy, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
            gradients[scale] = np.asarray(np.hypot(gu, gv))
        return values, gradients


def align(
    images: tuple[np.ndarray, np.ndarray, np.ndarray],
    scale: float,
    index: np.ndarray,
    *,
    camera: Camera,
    origin: tuple[int, int],
    points: Points,
    groups: np.ndarray,
    motion: np.ndarray,
    mean: np.ndarray,
    prior: np.ndarray,
    centres: np.ndarray,
    iterations: int,
    huber: float,
    tukey: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on every group's planar motion at once, at image ``scale``.

    The points ``index`` (m,) of ``points``, seen by ``camera`` in the region whose top-left pixel
    is ``origin``, belong to groups ``groups`` (m,); ``motion`` (g, 3) the groups' starting
    ``(dx, dy, dyaw)``, ``mean`` (g, 3) their prior's mean and ``prior`` (g, 3, 3) its precision
    times the grey-level variance, ``centres`` (g, 3) what they turn about. Returns the motions
    (g, 3) and each group's total Huber weight (g,) in full-resolution pixels. Residuals past
    ``huber`` weigh less; ``tukey`` > 0 weighs with Tukey's biweight of that scale instead (a
    residual past it has no weight at all)."""
    xi = np.array(motion, dtype=float)
    weight_sum = np.zeros(len(motion))
    if len(index) == 0:
        return xi, weight_sum
    rel = points.world[index] - centres[groups]
    system = Linearised(
        camera,
        origin,
        images,
        scale,
        template=points.template[scale][index],
        rel=rel,
        groups=groups,
    )
    robust = (tukey, True) if tukey > 0 else (huber, False)
    for _ in range(iterations):
        sums = system.sums(xi, centres, *robust)
        hess = sums[:, [0, 1, 2, 1, 3, 4, 2, 4, 5]].reshape(len(xi), 3, 3) + prior
        grad = sums[:, 6:9] + np.einsum("gi,gij->gj", xi - mean, prior)
        xi = xi - np.linalg.solve(hess, grad[:, :, None])[:, :, 0]
        weight_sum = sums[:, 9] / scale**2
    return xi, weight_sum


class Linearised:
    """The grey-level residuals of a set of points under their groups' planar motions, and their
    Gauss-Newton normal equations, at one image level.

    ``rel`` (m, 3): each point's offset from its group's centre at the reference, metres world frame;
    ``groups`` (m,) sorted; ``template`` (m,) the reference grey levels; ``images`` the level's
    band-passed image and gradients; ``origin`` the region's top-left pixel ``(u0, v0)``.
    """

    def __init__(
        self,
        camera: Camera,
        origin: tuple[int, int],
        images: tuple[np.ndarray, np.ndarray, np.ndarray],
        scale: float,
        *,
        template: np.ndarray,
        rel: np.ndarray,
        groups: np.ndarray,
    ) -> None:
        self.camera, self.origin, self.images, self.scale = camera, origin, images, scale
        self.template, self.groups = template, groups
        rot = camera.rotation
        # camera-frame point = base[group] + cos(yaw) pa + sin(yaw) pb + pz (Rz(yaw) rel, then to
        # camera axes), component by component in float32 (per-point arrays are the cost here)
        self.pa = (rel[:, :1] * rot[0] + rel[:, 1:2] * rot[1]).T.astype(np.float32)
        self.pb = (rel[:, :1] * rot[1] - rel[:, 1:2] * rot[0]).T.astype(np.float32)
        self.pz = (rel[:, 2:3] * rot[2]).T.astype(np.float32)
        n_groups = int(groups.max()) + 1
        # groups are sorted (points are stored block by block): sums are reductions over runs
        starts = np.searchsorted(groups, np.arange(n_groups))
        self.empty = np.diff(np.append(starts, len(groups))) == 0
        self.starts = np.minimum(starts, len(groups) - 1)
        self.cols = np.empty((len(groups), 10), np.float32)

    def sums(self, xi: np.ndarray, centres: np.ndarray, scale_r: float, redescending: bool) -> np.ndarray:
        """Per group (g, 10): the 6 entries of J^T W J (xx, xy, xt, yy, yt, tt), J^T W r (3) and the
        total weight, at motions ``xi`` (g, 3) about ``centres`` (g, 3); weights Huber of threshold
        ``scale_r``, or with ``redescending`` Tukey's biweight of that scale."""
        cam, g, scale = self.camera, self.groups, self.scale
        rot, f = cam.rotation, cam.focal
        img, gx, gy = self.images
        h, w = img.shape
        n = len(xi)
        base = ((centres[:n] + np.column_stack([xi[:, :2], np.zeros(n)]) - cam.position) @ rot).astype(np.float32)
        c = np.cos(xi[:, 2]).astype(np.float32)[g]
        sn = np.sin(xi[:, 2]).astype(np.float32)[g]
        pa, pb, pz = self.pa, self.pb, self.pz
        px, py, pzc = (base[g, k] + c * pa[k] + sn * pb[k] + pz[k] for k in range(3))
        zinv = -1.0 / pzc
        u0, v0 = self.origin
        mu = ((0.5 * cam.width - 0.5 + f * px * zinv - u0 + 0.5) * scale - 0.5).astype(np.float32)[None, :]
        mv = ((0.5 * cam.height - 0.5 - f * py * zinv - v0 + 0.5) * scale - 0.5).astype(np.float32)[None, :]
        inside = (mu[0] >= 0) & (mu[0] <= w - 1) & (mv[0] >= 0) & (mv[0] <= h - 1)
        val = cv2.remap(img, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        gu = cv2.remap(gx, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0] * scale
        gv = cv2.remap(gy, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0] * scale
        # the grey level's derivative by the camera-frame point (z backwards), then by the motion
        fz = f * zinv
        dx, dy, dz = gu * fz, -gv * fz, (gu * px - gv * py) * fz * zinv
        j0 = dx * rot[0, 0] + dy * rot[0, 1] + dz * rot[0, 2]
        j1 = dx * rot[1, 0] + dy * rot[1, 1] + dz * rot[1, 2]
        j2 = dx * (c * pb[0] - sn * pa[0]) + dy * (c * pb[1] - sn * pa[1]) + dz * (c * pb[2] - sn * pa[2])
        res = val - self.template
        mag = np.abs(res)
        if redescending:
            wts = np.where(mag < scale_r, (1.0 - (mag / scale_r) ** 2) ** 2, 0.0) * inside
        else:
            wts = np.where(mag <= scale_r, 1.0, scale_r / np.maximum(mag, 1e-9)) * inside
        wj0, wj1, wj2 = wts * j0, wts * j1, wts * j2
        cols = self.cols
        for k, col in enumerate((wj0 * j0, wj0 * j1, wj0 * j2, wj1 * j1, wj1 * j2, wj2 * j2)):
            cols[:, k] = col
        cols[:, 6], cols[:, 7], cols[:, 8], cols[:, 9] = wj0 * res, wj1 * res, wj2 * res, wts
        sums = np.zeros((n, 10))
        reduced = np.add.reduceat(cols, self.starts, axis=0).astype(float)
        reduced[self.empty] = 0.0
        sums[: len(reduced)] = reduced
        return sums
