"""The tower perturbation ``p`` from the rig camera's frames alone.

The state's ``p`` (records.STATE_FIELDS) is the tower's displacement from the unperturbed tower:
the mean, over every block but the pushed one, of ``sqrt(|dx|^2 + (r_g dtheta)^2)`` (translation
of its centre, rotation angle times the radius of gyration 0.023 m; ``TowerSim.tower_perturbation``,
``TruthWatch.perturbation``), metres. :class:`PerturbationEstimator` estimates it from what a real
robot knows: the calibrated :class:`~jenga_core.perception.camera.Camera`, the tower's design
(:func:`~jenga_core.perception.layout.nominal_slots` of its
:class:`~jenga_core.sim.blocks.TowerSpec`), the first frame of the game (the unperturbed tower),
which block is being pushed and which blocks were taken out, left displaced or laid on top.

Method (direct image alignment of each block against the first frame; no segmentation, no learning):

- **Reference.** Every pixel of the tower's image region in the first frame is cast as a ray into
  the nominal layout (oriented boxes): the nearest block it hits owns it, and the hit is the pixel's
  3D point on that block's face (world frame, metres). A block's *template* is its own pixels: their
  3D points and their grey levels in the first frame, band-passed (a Gaussian blur of
  ``blur_sigma`` less one of ``highpass_sigma``: the flat-coloured blocks' only texture is their
  edges, and the band-pass drops a face's uniform change of brightness as it turns to the light,
  which direct alignment on raw grey levels reads as motion), at each scale of ``levels``.
- **Motion model.** Each block moves rigidly in the table plane: ``xi = (dx, dy, dyaw)`` (metres,
  metres, radians, world frame), its points ``X -> c + Rz(dyaw) (X - c) + (dx, dy, 0)`` about its
  reference centre ``c``. A Jenga tower's blocks slide and twist in their layers.
- **Alignment.** First the whole tower as one rigid planar motion about its axis (at
  ``global_level``, a quarter of the resolution, from the last frame's: a rigid shift of ten pixels
  is caught); then every block at once (vectorised: per-block normal equations are sums over its
  points), coarse to fine: Gauss-Newton on the residual between the template and the present frame
  sampled where the block's points project after its motion (through the camera model at their own
  depth), Huber weights and, at the finest level, Tukey's biweight (an occluder's pixels get no
  weight), and a Gaussian prior centred on the tower's motion (plus the block's known offset, see
  below): ``prior_translation_sd`` across the view, ``prior_along_view_sd`` along it (tighter: see
  below) and ``prior_rotation_sd`` in yaw (a block seen by one end face cannot tell a turn from a
  sideways shift). Only points near edges (``min_gradient``) take part at the per-block levels.
- **Masking.** The pushed block is left out, and so is every point inside the image of the pushed
  block's slot swept ``sweep`` metres along its long axis both ways (where it slides out and the
  fingertip follows it), dilated by ``exclude_margin`` pixels; so are the points within the image
  of the fingertip (when its pose is given: the robot knows it) and, for each block left displaced
  by a push (:meth:`~PerturbationEstimator.moved`), the other blocks' points in the image of its
  box swept from its reference pose to where it was left (it covers or uncovers them). Blocks
  :meth:`~PerturbationEstimator.gone` are not estimated; moved blocks start (and have their prior)
  where the robot left them; blocks :meth:`~PerturbationEstimator.placed` on top take their template
  from the frame they were laid in (their new reference, as ``TruthWatch.placed`` moves the
  truth's).
- **Perturbation.** Each estimated block's displacement ``d_b = sqrt(dx^2 + dy^2 + (r_g dyaw)^2)``
  less a noise floor (``sqrt(max(d_b^2 - floor^2, 0))``: the norm of a noisy vector is biased
  upwards, and 53 such biases would add up to a false perturbation), averaged over the blocks with
  an estimate (those without one, gone or unseen, count at the mean of the others).

What the camera cannot see, and how this ``p`` relates to the truth's and the paper's. One camera
measures a block's motion across its line of sight well (about a pixel a millimetre at the rig's
0.6 m) and its motion *along* the line of sight hardly at all (only as a change of scale: a
twentieth of a pixel for a millimetre, at a face's end). Rotation about the line of sight shows as
an image rotation and is seen; rotations about the other two axes show only as foreshortening. The
planar model turns the missing depth into a constraint: with ``dz = 0`` a horizontal motion along
the view direction shows as a vertical image motion scaled by the sine of the camera's downward
pitch (about 15 degrees for the rig: 0.26), so it is seen, but with four times the noise of a
motion across the view, and per block it is held close to the whole tower's motion by the tighter
prior. What the model leaves out is read wrongly: a vertical motion (a block lifted, the tower
tilting) comes out as horizontal motion along the view (a rigid 2, 5, 10 mm lift of the whole tower
reads as a perturbation of about 5, 11, 22 mm); roll and pitch of single blocks are not modelled.
The truth's ``p`` is over all blocks' full 3D poses; this one over their planar motion as the
camera sees it. The paper's robot, too, gets ``p`` from its vision (a "net displacement with
respect to an unperturbed tower", its units unstated: the PPO thresholds 0.08 and 0.4 are not in
these metres).

Frames: world frame (z up, table at z = 0), metres, radians. Images (H, W, 3) uint8 RGB or (H, W)
uint8 grey, of the camera's size. Pixels ``(u, v)`` as :mod:`jenga_core.perception.camera`.

Not thread-safe: one estimator per session thread.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from jenga_core.perception.camera import Camera
from jenga_core.perception.layout import Slot, cuboid_corners, nominal_slots, tower_height
from jenga_core.perception.registration import Levels, Points, align, cast_rays, gray_frame, yaw_matrix
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.tower import RADIUS_OF_GYRATION


@dataclass(frozen=True)
class PerturbationConfig:
    """How :class:`PerturbationEstimator` aligns blocks (pixels, grey levels 0-255, SI units)."""

    levels: tuple[float, ...] = (0.5, 1.0)
    """Image scales of the per-block alignment, coarse to fine (1.0: the camera's full resolution)."""
    iterations: tuple[int, ...] = (3, 1)
    """Gauss-Newton iterations at each of ``levels``."""
    global_level: float = 0.25
    """Scale of the whole-tower rigid fit that starts the first frame (0: none)."""
    global_iterations: int = 8
    global_refine: int = 3
    """Iterations of the whole-tower fit at the first of ``levels`` after ``global_level``."""
    blur_sigma: float = 1.0
    """Gaussian blur of each level's image, pixels of that level (widens the blocks' edges, the only
    texture flat-coloured blocks have)."""
    highpass_sigma: float = 3.0
    """Each level's image less its blur by this sigma (pixels; 0: none): a band-pass that leaves the
    edges and drops a face's uniform change of brightness as it turns to the light (which direct
    alignment on grey levels reads as motion)."""
    huber: float = 4.0
    """Huber threshold of the grey-level residual: larger residuals (occluders) weigh less."""
    tukey: float = 12.0
    """Scale of Tukey's biweight on the residual at the finest level (0: Huber there too): an
    occluder's pixels get no weight at all once the coarser levels have brought the blocks close."""
    intensity_sd: float = 2.0
    """Grey-level noise the prior is weighed against."""
    prior_translation_sd: float = 0.003
    """Prior std of each block's translation across the camera's view (horizontal, perpendicular to
    it) about the whole tower's motion, metres."""
    prior_along_view_sd: float = 0.001
    """Prior std of each block's horizontal translation along the camera's view about the whole
    tower's motion, metres: tighter, the camera sees it at a quarter of the gain (see the module
    docstring), so a block takes the tower's motion there unless its edges say otherwise."""
    prior_rotation_sd: float = 0.01
    """Prior std of each block's yaw about the whole tower's, radians (about 0.6 degrees): a block
    seen by one end face only cannot tell a turn from a sideways shift."""
    min_moved: float = 0.003
    """A block told :meth:`~PerturbationEstimator.moved` by less than this (metres) counts as not moved."""
    moved_prior_scale: float = 3.0
    """A block left displaced by a push (:meth:`PerturbationEstimator.moved`) has its prior's stds
    divided by this: pushed out, it shows faces its template lacks (its sides, its neighbours'
    faces it no longer covers), and aligning it on its old look walks it a few millimetres off."""
    prior_tower_sd: float = 0.05
    """Prior std of the whole tower's translation, metres (weak)."""
    prior_tower_rotation_sd: float = 0.2
    """Prior std of the whole tower's yaw, radians (weak)."""
    noise_floor: float = 3e-4
    """Per-block displacement taken as noise, metres (see the module docstring)."""
    radius_of_gyration: float = RADIUS_OF_GYRATION
    sweep: float = 0.06
    """How far (metres) along its long axis, both ways, the pushed block's slot is swept for the
    exclusion mask: the block sliding out on one side, the fingertip following it on the other."""
    exclude_margin: int = 3
    """Dilation of the exclusion mask, pixels."""
    roi_margin: int = 24
    """Pixels around the tower's image kept for the alignment (the largest image motion expected)."""
    top_layers: int = 3
    """Layers above the original tower kept in the region (where blocks are laid)."""
    min_gradient: float = 1.0
    """Points of the per-block levels need this template gradient (band-passed grey levels per
    pixel of the level): flat face interiors are left out (the whole-tower fit keeps them)."""
    min_weight: float = 15.0
    """A block needs this much Huber weight (about that many unoccluded pixels) at full resolution
    to get an estimate."""

    def __post_init__(self) -> None:
        if not self.levels or len(self.levels) != len(self.iterations):
            raise ValueError(
                f"PerturbationConfig needs one iteration count per level, got {self.levels}, {self.iterations}"
            )
        if any(not 0.0 < s <= 1.0 for s in self.levels) or list(self.levels) != sorted(set(self.levels)):
            raise ValueError(f"PerturbationConfig.levels must rise (coarse to fine) in (0, 1], got {self.levels}")
        if any(n < 1 for n in self.iterations) or self.global_iterations < 0 or self.global_refine < 0:
            raise ValueError("PerturbationConfig iteration counts must be >= 1 (global ones: >= 0)")
        if not 0.0 <= self.global_level <= 1.0:
            raise ValueError(f"PerturbationConfig.global_level must be in [0, 1], got {self.global_level}")
        positive = (
            "blur_sigma",
            "huber",
            "intensity_sd",
            "prior_translation_sd",
            "prior_along_view_sd",
            "prior_rotation_sd",
            "prior_tower_sd",
            "prior_tower_rotation_sd",
            "moved_prior_scale",
        )
        for name in positive:
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"PerturbationConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "min_moved",
            "noise_floor",
            "radius_of_gyration",
            "sweep",
            "min_weight",
            "highpass_sigma",
            "tukey",
            "min_gradient",
        ):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"PerturbationConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.exclude_margin < 0 or self.roi_margin < 0 or self.top_layers < 0:
            raise ValueError("PerturbationConfig margins and top_layers must be >= 0")


@dataclass(frozen=True, eq=False)
class PerturbationEstimate:
    """One frame's estimate.

    ``p`` metres (the state's ``p``); ``motion`` (n_blocks, 3) each block's ``(dx, dy, dyaw)`` from
    its reference pose (metres, metres, radians, world frame), NaN where there is no estimate;
    ``displacement`` (n_blocks,) metres, each block's ``sqrt(dx^2 + dy^2 + (r_g dyaw)^2)`` less the
    noise floor, NaN where there is none (the pushed block, gone or unseen blocks); ``weight``
    (n_blocks,) the Huber weight (about the unoccluded pixels) behind each estimate at full
    resolution; ``exclude`` the block left out.
    """

    p: float
    motion: np.ndarray
    displacement: np.ndarray
    weight: np.ndarray
    exclude: BlockId | None


def top_slot_pose(
    spec: TowerSpec, block: BlockId, slot: tuple[int, int], origin: tuple[float, float] = (0.0, 0.0)
) -> tuple[np.ndarray, float]:
    """The nominal pose of ``block`` laid in top slot ``slot`` = (layer, position) (``layer >=
    spec.layers``; :class:`~jenga_core.primitives.extract.TopLayout`'s slots): its centre (3,)
    metres and yaw radians, world frame, for a tower standing at ``origin``. Layers above the tower
    are taken at the mean block height each; the side-by-side pitch is the block's width plus the
    side gap, as the extract/place primitive lays blocks."""
    layer, position = slot
    if layer < spec.layers or position not in (0, 1, 2):
        raise ValueError(f"{slot} is not a top slot of a tower of {spec.layers} layers")
    dims = spec.block(block)
    mean_height = float(np.mean([b.height for b in spec.blocks]))
    z = tower_height(spec) + (layer - spec.layers) * mean_height + dims.height / 2
    off = (position - 1) * (dims.width + spec.config.side_gap)
    even = layer % 2 == 0
    x, y = (0.0, off) if even else (off, 0.0)
    return np.array([origin[0] + x, origin[1] + y, z]), 0.0 if even else float(np.pi / 2)


class PerturbationEstimator:
    """Estimates the tower perturbation ``p`` from camera frames (see the module docstring).

    ``camera``: the calibrated pinhole model of the frames; ``spec``: the tower's design, standing at
    ``origin`` (x, y metres); ``reference``: the first frame of the game, (H, W, 3) uint8 RGB (the
    unperturbed tower, the fingertip parked). Call :meth:`estimate` with each frame and the block
    being pushed; tell it :meth:`gone`, :meth:`moved` and :meth:`placed` as the game goes.
    ``last`` is the last estimate.
    """

    def __init__(
        self,
        camera: Camera,
        spec: TowerSpec,
        reference: np.ndarray,
        config: PerturbationConfig | None = None,
        origin: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.camera = camera
        self.spec = spec
        self.config = config or PerturbationConfig()
        self.slots: list[Slot] = nominal_slots(spec, origin)
        self.n_blocks = len(self.slots)
        self.centres = np.array([s.position for s in self.slots])
        """Each block's reference centre (n_blocks, 3), metres: its slot, or where it was laid."""
        self.centre = np.array([*np.mean(self.centres[:, :2], axis=0), 0.0])
        """The tower's axis on the table (3,), metres: the whole-tower fit turns about it."""
        self.absent: set[int] = set()
        """Blocks (``BlockId.index``) not estimated: gone from the tower and not laid on top."""
        self.offset = np.zeros((self.n_blocks, 3))
        """Each block's known ``(dx, dy, dyaw)`` from its reference (:meth:`moved`; zero otherwise)."""
        self.tower_motion = np.zeros(3)
        """The last whole-tower rigid fit ``(dx, dy, dyaw)`` about :attr:`centre` (the next starts there)."""
        self.last: PerturbationEstimate | None = None
        self._hidden: np.ndarray | None = None
        self._first = list(self.slots)
        """The nominal slots (a gone block's hole is at its first slot)."""
        self._laid: set[int] = set()
        self._removed: set[int] = set()
        cfg = self.config
        view = -camera.rotation[:2, 2]
        along = view / max(float(np.linalg.norm(view)), 1e-12)
        across = np.array([-along[1], along[0]])
        block_prior = np.zeros((3, 3))
        block_prior[:2, :2] = np.outer(across, across) / cfg.prior_translation_sd**2
        block_prior[:2, :2] += np.outer(along, along) / cfg.prior_along_view_sd**2
        block_prior[2, 2] = 1 / cfg.prior_rotation_sd**2
        self._block_prior = cfg.intensity_sd**2 * block_prior
        """Precision (3, 3) of a block's motion about the tower's (times the grey-level variance)."""
        sd = cfg.prior_tower_sd
        self._tower_prior = cfg.intensity_sd**2 * np.diag([1 / sd**2, 1 / sd**2, 1 / cfg.prior_tower_rotation_sd**2])
        self._scales = sorted({*cfg.levels, *([cfg.global_level] if cfg.global_level > 0 else [])})
        gray = gray_frame(reference, camera)
        self._roi = self._region()
        self._levels = Levels(self._roi, tuple(self._scales), cfg.blur_sigma, cfg.highpass_sigma)
        x0, y0, x1, y1 = self._roi
        us, vs = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
        pixels = np.stack([us.ravel(), vs.ravel()], axis=1).astype(float)
        owner, world = cast_rays(camera, pixels, list(self.slots))
        keep = np.flatnonzero(owner >= 0)
        keep = keep[np.argsort(owner[keep], kind="stable")]
        values, gradients = self._levels.templates(gray, pixels[keep])
        self._points = Points(owner[keep], world[keep], pixels[keep], values, gradients, cfg.min_gradient)

    # -- the game's events ---------------------------------------------------------------
    def gone(self, block: BlockId) -> None:
        """``block`` has left the tower (extracted): no longer estimated until :meth:`placed`."""
        self._check(block)
        self.absent.add(block.index)
        if block.index not in self._laid:
            self._removed.add(block.index)
        self.offset[block.index] = 0.0
        self._hidden = None

    def moved(self, block: BlockId, position: np.ndarray, yaw: float) -> None:
        """``block`` stays where its push left it: centre ``position`` (3,) metres and ``yaw`` radians,
        world frame (the block estimator's last estimate); later frames start it there, its prior
        held close to it (``moved_prior_scale``). A pose within ``min_moved`` metres of the block's
        reference is taken as no move (the alignment finds small motions itself, and the block
        estimator's error is of that size)."""
        self._check(block)
        slot = self.slots[block.index]
        d = np.asarray(position, dtype=float)[:2] - self.centres[block.index, :2]
        dyaw = float((yaw - slot.yaw + np.pi / 2) % np.pi - np.pi / 2)
        if float(np.hypot(d[0], d[1])) < self.config.min_moved:
            d, dyaw = np.zeros(2), 0.0
        self.offset[block.index] = [d[0], d[1], dyaw]
        self._hidden = None

    def placed(self, block: BlockId, image: np.ndarray, position: np.ndarray, yaw: float) -> None:
        """``block`` was laid on top at centre ``position`` (3,) metres, ``yaw`` radians (world frame;
        where the robot put it): ``image`` (H, W, 3) uint8, a frame after it was laid, is its new
        reference, and it is estimated again from there."""
        self._check(block)
        gray = gray_frame(image, self.camera)
        i = block.index
        laid = Slot(block, np.asarray(position, dtype=float).copy(), float(yaw), self.slots[i].dims)
        boxes: list[Slot | None] = [None if k in self.absent else s for k, s in enumerate(self.slots)]
        boxes[i] = laid
        x0, y0, x1, y1 = self._roi
        corners = cuboid_corners(laid.position[None, :], np.array([laid.yaw]), laid.dims)[0]
        uv = self.camera.project(corners)
        lo = np.maximum(np.floor(uv.min(axis=0)).astype(np.int64), [x0, y0])
        hi = np.minimum(np.ceil(uv.max(axis=0)).astype(np.int64) + 1, [x1, y1])
        us, vs = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]))
        pixels = np.stack([us.ravel(), vs.ravel()], axis=1).astype(float)
        owner, world = cast_rays(self.camera, pixels, boxes)
        mine = owner == i
        new, new_gradient = self._levels.templates(gray, pixels[mine])
        old = self._points.block != i
        pts = self._points
        blocks = np.concatenate([pts.block[old], np.full(int(mine.sum()), i, dtype=np.int64)])
        order = np.argsort(blocks, kind="stable")
        self._points = Points(
            blocks[order],
            np.concatenate([pts.world[old], world[mine]])[order],
            np.concatenate([pts.pixel[old], pixels[mine]])[order],
            {s: np.concatenate([pts.template[s][old], new[s]])[order] for s in self._scales},
            {s: np.concatenate([pts.gradient[s][old], new_gradient[s]])[order] for s in self._scales},
            self.config.min_gradient,
        )
        self.slots[i] = laid
        self.centres[i] = laid.position
        self.offset[i] = 0.0
        self.absent.discard(i)
        self._laid.add(i)
        self._hidden = None

    # -- estimating ----------------------------------------------------------------------
    def estimate(
        self,
        image: np.ndarray,
        exclude: BlockId | None = None,
        fingertip: tuple[np.ndarray, float] | None = None,
    ) -> PerturbationEstimate:
        """The perturbation in ``image`` (H, W, 3) uint8 RGB (or (H, W) grey) with ``exclude`` (the
        block being pushed, or None) left out: a :class:`PerturbationEstimate`. ``fingertip``: the
        robot's fingertip as ``(centre (3,) metres world frame, radius metres)`` (its own pose,
        forward kinematics): the pixels it may cover are left out too."""
        if exclude is not None:
            self._check(exclude)
        gray = gray_frame(image, self.camera)
        cfg = self.config
        pts = self._points
        active = np.ones(self.n_blocks, bool)
        active[sorted(self.absent)] = False
        if exclude is not None:
            active[exclude.index] = False
        point_ok = active[pts.block]
        if exclude is not None:
            point_ok &= ~self._sweep_mask(exclude)
        if self._hidden is None:
            self._hidden = self._hidden_by_changes()
        point_ok &= ~self._hidden
        if fingertip is not None:
            point_ok &= ~self._disc_mask(np.asarray(fingertip[0], dtype=float), float(fingertip[1]))
        images = {s: self._levels.images(gray, s) for s in self._scales}
        if cfg.global_level > 0 and cfg.global_iterations > 0:
            self.tower_motion = self._whole_tower(images, point_ok & ~self._offset_points())
        start = self._rigid(self.tower_motion) + self.offset
        motion, weight = start.copy(), np.zeros(self.n_blocks)
        for k, (scale, iters) in enumerate(zip(cfg.levels, cfg.iterations, strict=True)):
            index = pts.on_level(scale)
            index = index[point_ok[index]]
            last = k == len(cfg.levels) - 1
            motion, weight = align(
                images[scale],
                scale,
                index,
                camera=self.camera,
                origin=self._roi[:2],
                points=self._points,
                groups=pts.block[index],
                motion=motion,
                mean=start,
                prior=self._block_priors(),
                centres=self.centres,
                iterations=iters,
                huber=cfg.huber,
                tukey=cfg.tukey if last else 0.0,
            )
        seen = active & (weight >= cfg.min_weight)
        motion[~seen] = np.nan
        d2 = motion[:, 0] ** 2 + motion[:, 1] ** 2 + (cfg.radius_of_gyration * motion[:, 2]) ** 2
        displacement = np.sqrt(np.maximum(d2 - cfg.noise_floor**2, 0.0))
        p = float(np.nanmean(displacement)) if seen.any() else 0.0
        self.last = PerturbationEstimate(p, motion, displacement, weight, exclude)
        return self.last

    # -- internals -----------------------------------------------------------------------
    def _check(self, block: BlockId) -> None:
        if not 0 <= block.index < self.n_blocks:
            raise ValueError(f"no block {block} in a tower of {self.spec.layers} layers")

    def _region(self) -> tuple[int, int, int, int]:
        """The tower's image region ``(u0, v0, u1, v1)`` (exclusive ends), clipped to the image: the
        nominal layout and ``top_layers`` more, padded by ``roi_margin`` pixels."""
        cfg = self.config
        pts = np.concatenate([cuboid_corners(s.position[None, :], np.array([s.yaw]), s.dims)[0] for s in self.slots])
        top = float(pts[:, 2].max())
        height = max(s.dims.height for s in self.slots)
        lifted = pts[pts[:, 2] > top - 1e-9].copy()
        lifted[:, 2] = top + cfg.top_layers * height
        uv = self.camera.project(np.concatenate([pts, lifted]))
        m = cfg.roi_margin
        u0 = int(max(np.floor(uv[:, 0].min()) - m, 0))
        v0 = int(max(np.floor(uv[:, 1].min()) - m, 0))
        u1 = int(min(np.ceil(uv[:, 0].max()) + m + 1, self.camera.width))
        v1 = int(min(np.ceil(uv[:, 1].max()) + m + 1, self.camera.height))
        if u1 <= u0 or v1 <= v0:
            raise ValueError("the tower is not in the camera's image")
        return u0, v0, u1, v1

    def _sweep_mask(self, block: BlockId) -> np.ndarray:
        """(n_points,) bool: points whose reference pixel is in the image of ``block``'s slot swept
        ``sweep`` metres both ways along its long axis (dilated by ``exclude_margin`` pixels)."""
        slot = self.slots[block.index]
        sweep = self.config.sweep
        return self._hull_mask([slot.position - sweep * slot.axis, slot.position + sweep * slot.axis], slot)

    def _hull_mask(self, centres: list[np.ndarray], slot: Slot, yaws: list[float] | None = None) -> np.ndarray:
        """(n_points,) bool: points whose reference pixel is in the convex hull of the images of
        ``slot``'s box at ``centres`` (each (3,), metres; at ``yaws``, default the slot's), dilated by
        ``exclude_margin`` pixels."""
        cfg = self.config
        yaw = np.array(yaws if yaws is not None else [slot.yaw] * len(centres))
        corners = cuboid_corners(np.array(centres), yaw, slot.dims).reshape(-1, 3)
        x0, y0, x1, y1 = self._roi
        uv = self.camera.project(corners) - [x0, y0]
        mask: np.ndarray = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
        if cfg.exclude_margin > 0:
            k = 2 * cfg.exclude_margin + 1
            mask = cv2.dilate(mask, np.ones((k, k), np.uint8))
        pix = self._points.pixel.astype(np.int64)
        return np.asarray(mask[pix[:, 1] - y0, pix[:, 0] - x0], dtype=bool)

    def _hidden_by_changes(self) -> np.ndarray:
        """(n_points,) bool: points of other blocks whose look the game has changed: in the image of a
        block left displaced (:meth:`moved`; its box swept from its reference pose to where it was
        left: it covers or uncovers them), of a gone block's slot (their edges against it now border
        a hole) and of a block laid on top (it covers them)."""
        hidden = np.zeros(len(self._points.block), bool)
        others = self._points.block
        for i in range(self.n_blocks):
            slot, d = self.slots[i], self.offset[i]
            if i in self._removed:
                hidden |= self._hull_mask([self._first[i].position], self._first[i]) & (others != i)
            if i in self._laid:
                hidden |= self._hull_mask([slot.position], slot) & (others != i)
            if np.any(d != 0.0) and i not in self.absent:
                now = self.centres[i] + np.array([d[0], d[1], 0.0])
                region = self._hull_mask([self.centres[i], now], slot, [slot.yaw, slot.yaw + float(d[2])])
                hidden |= region & (others != i)
        return hidden

    def _disc_mask(self, centre: np.ndarray, radius: float) -> np.ndarray:
        """(n_points,) bool: points whose reference pixel is within the image of a sphere (centre (3,)
        metres, radius metres) plus ``exclude_margin`` and ``roi_margin / 4`` pixels (its motion)."""
        if radius < 0 or np.shape(centre) != (3,):
            raise ValueError(f"a fingertip is a centre (3,) and a radius >= 0 m, got {np.shape(centre)}, {radius}")
        depth = float(self.camera.depth(centre[None, :])[0])
        if depth <= 0:
            return np.zeros(len(self._points.block), bool)
        uv = self.camera.project(centre[None, :])[0]
        r = self.camera.focal * radius / depth + self.config.exclude_margin + self.config.roi_margin / 4
        return np.asarray(np.sum((self._points.pixel - uv) ** 2, axis=1) <= r * r)

    def _block_priors(self) -> np.ndarray:
        """Each block's prior precision (n_blocks, 3, 3); a block left displaced by a push is held
        ``moved_prior_scale`` times closer to where the robot left it."""
        priors = np.repeat(self._block_prior[None, :, :], self.n_blocks, axis=0)
        priors[np.any(self.offset != 0.0, axis=1)] *= self.config.moved_prior_scale**2
        return priors

    def _offset_points(self) -> np.ndarray:
        """(n_points,) bool: points of blocks with a known offset (left displaced by a push)."""
        return np.asarray(np.any(self.offset != 0.0, axis=1)[self._points.block])

    def _rigid(self, tower: np.ndarray) -> np.ndarray:
        """Each block's ``(dx, dy, dyaw)`` (n_blocks, 3) when the whole tower moves rigidly by
        ``tower`` (3,) ``(dx, dy, dyaw)`` about :attr:`centre`."""
        rot = yaw_matrix(float(tower[2]))
        shifted = (self.centres - self.centre) @ rot.T + self.centre + [tower[0], tower[1], 0.0]
        return np.column_stack([(shifted - self.centres)[:, :2], np.full(self.n_blocks, tower[2])])

    def _whole_tower(
        self, images: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]], point_ok: np.ndarray
    ) -> np.ndarray:
        """One rigid planar motion (3,) of the whole tower about its axis, from the points
        ``point_ok`` (n_points,) bool, starting from the last one: ``global_iterations`` at
        ``global_level``, then ``global_refine`` at the first of ``levels`` (the coarse level alone
        fixes the motion along the view to about a millimetre, and every block is held near it)."""
        cfg = self.config
        xi = self.tower_motion.copy()
        steps = [(cfg.global_level, cfg.global_iterations, False), (cfg.levels[0], cfg.global_refine, True)]
        for scale, iterations, edges in steps:
            index = self._points.on_level(scale, edges=edges)
            index = index[point_ok[index]]
            if len(index) == 0 or iterations == 0:
                continue
            fit, _ = align(
                images[scale],
                scale,
                index,
                camera=self.camera,
                origin=self._roi[:2],
                points=self._points,
                groups=np.zeros(len(index), np.int64),
                motion=xi[None, :],
                mean=np.zeros((1, 3)),
                prior=self._tower_prior[None, :, :],
                centres=self.centre[None, :],
                iterations=iterations,
                huber=cfg.huber,
            )
            xi = np.asarray(fit[0])
        return xi
