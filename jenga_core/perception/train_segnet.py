"""Training :class:`~jenga_core.perception.segnet.SegNet` on synthetic frames of the emulated rig.

Frames come from :class:`~jenga_core.perception.synthetic.FrameRenderer` (randomised towers, lights,
colours and camera pose, instance masks from MuJoCo's segmentation rendering; a share rendered
with the plain rig look), are cropped to the 280x280 patch, turned into class targets
(:func:`~jenga_core.perception.segnet.seam_targets`) and kept in memory. Training draws random
square crops, augments them (brightness, per-channel gain, contrast, gamma, Gaussian noise and
blur) and minimises a class-weighted cross-entropy with Adam and a cosine learning-rate decay.
Seeded: torch's global generator is seeded with ``seed`` and every draw comes from generators
made from it (bit-identical runs on one machine and thread count, as far as torch allows).

The command line is ``jenga train-segnet`` (:mod:`server.cli.train`)::

    jenga train-segnet --seed 0 --frames 600 --epochs 30 --validation 40 --out data/perception/segnet.npz

The data options (``--plain-share``, ``--plain-disturbed``, ``--min-pushed``, ``--max-pushed``,
``--push-range``, ``--shadow-share``) default to the data that command used; the file's metadata
records the full command with them. Held-out frames are drawn with the same options.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as nnf

from jenga_core.perception.camera import PATCH_SIZE
from jenga_core.perception.classical import ClassicalSegmenter
from jenga_core.perception.segment import score_segmentation
from jenga_core.perception.segnet import (
    N_CLASSES,
    SegNet,
    SegNetConfig,
    SegNetSegmenter,
    patch_tensor,
    seam_targets,
)
from jenga_core.perception.synthetic import FrameRenderer, SyntheticConfig
from jenga_core.sim.blocks import TowerSpec
from jenga_core.sim.tower import TowerSim

_SCORE_MIN_AREA = 30
"""True instances under this many pixels are left out of the IoU (as ``jenga bench perception``)."""


@dataclass(frozen=True)
class TrainConfig:
    """How the network is trained. ``epochs``: passes over the frames, one random ``crop`` x
    ``crop`` crop (pixels, a multiple of the network's) per frame a pass; ``class_weights``:
    cross-entropy weights of background, interior and seam; ``threads``: torch threads."""

    seed: int = 0
    frames: int = 600
    epochs: int = 25
    batch: int = 8
    crop: int = 144
    lr: float = 3e-3
    final_lr: float = 1e-4
    weight_decay: float = 1e-5
    class_weights: tuple[float, float, float] = (1.0, 1.0, 4.0)
    plain_share: float = 0.1
    """Share of frames rendered with the plain rig look (no randomisation)."""
    plain_disturbed: bool = False
    """Plain-look frames show a disturbed tower (blocks moved and slid out, as randomised frames)
    instead of the tower as built."""
    threads: int = 1
    net: SegNetConfig = field(default_factory=SegNetConfig)
    synthetic: SyntheticConfig = field(default_factory=SyntheticConfig)

    def __post_init__(self) -> None:
        if self.frames < 1 or self.epochs < 1 or self.batch < 1 or self.threads < 1:
            raise ValueError("frames, epochs, batch and threads must be positive")
        if self.crop < self.net.multiple or self.crop % self.net.multiple or self.crop > PATCH_SIZE:
            raise ValueError(f"crop must be a multiple of {self.net.multiple} up to {PATCH_SIZE}, got {self.crop}")
        if not 0 < self.final_lr <= self.lr:
            raise ValueError(f"need 0 < final_lr <= lr, got {self.final_lr}, {self.lr}")
        if len(self.class_weights) != N_CLASSES or min(self.class_weights) <= 0:
            raise ValueError(f"class_weights must be {N_CLASSES} positive numbers, got {self.class_weights}")
        if not 0.0 <= self.plain_share <= 1.0:
            raise ValueError(f"plain_share is a share in [0, 1], got {self.plain_share}")


@dataclass(frozen=True, eq=False)
class PatchSet:
    """Patches in memory: ``images`` (n, 280, 280, 3) uint8 RGB, ``labels`` (n, 280, 280) int32
    instance labels and ``targets`` (n, 280, 280) uint8 classes."""

    images: np.ndarray
    labels: np.ndarray
    targets: np.ndarray

    def __len__(self) -> int:
        return len(self.images)


@dataclass(frozen=True)
class TrainReport:
    """What a run did: losses (mean training loss of each epoch), seconds spent rendering and
    training, and the final network's mean instance IoU on ``validation`` patches (with the
    classical baseline's on the same patches), NaN when none were given."""

    losses: tuple[float, ...]
    render_seconds: float
    train_seconds: float
    validation_iou: float = float("nan")
    classical_iou: float = float("nan")


def render_patches(
    n: int,
    seed: int,
    config: SyntheticConfig | None = None,
    *,
    plain_share: float = 0.0,
    plain_disturbed: bool = False,
    seam: int = 1,
) -> PatchSet:
    """``n`` patches of towers sampled from ``seed`` (``frames_per_tower`` frames a tower, built
    unsettled), randomised by a generator from ``seed``; each is the plain rig look with
    probability ``plain_share`` (of the tower as built, or with ``plain_disturbed`` of a disturbed
    tower). Renders with OpenGL on the calling thread."""
    config = config or SyntheticConfig()
    rng = np.random.default_rng(seed)
    images: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    while len(images) < n:
        spec = TowerSpec.sample(int(rng.integers(0, 2**31 - 1)))
        sim = TowerSim(spec, settle_time=0.0)
        with FrameRenderer(sim.model, spec, config) as renderer:
            for _ in range(min(config.frames_per_tower, n - len(images))):
                plain = rng.random() < plain_share
                if plain and plain_disturbed:
                    frame = renderer.render(sim.data, rng, look=False)
                else:
                    frame = renderer.render(sim.data, None if plain else rng)
                image, lab, _ = frame.patch()
                images.append(image)
                labels.append(lab)
    lab_arr = np.stack(labels).astype(np.int32)
    targets = np.stack([seam_targets(x, seam) for x in lab_arr])
    return PatchSet(np.stack(images), lab_arr, targets)


BLUR_SHARE = 0.33
"""The share of augmented patches that are blurred (a 3x3 Gaussian of random width)."""


def augment(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Photometric augmentation of a batch (b, 3, h, w) float32 in [0, 1]: brightness, per-channel
    gain, contrast, gamma, Gaussian noise, and a Gaussian blur on about a third of the images."""
    b = x.shape[0]

    def u(lo: float, hi: float, *shape: int) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(*shape, generator=gen)

    x = x * u(0.7, 1.3, b, 1, 1, 1) * u(0.9, 1.1, b, 3, 1, 1)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * u(0.7, 1.3, b, 1, 1, 1) + mean
    x = x.clamp(0.0, 1.0) ** u(0.8, 1.25, b, 1, 1, 1)
    blur = torch.rand(b, generator=gen) < BLUR_SHARE
    if bool(blur.any()):
        sigma = u(0.4, 1.0, 1)
        t = torch.arange(-1, 2, dtype=torch.float32)
        k1 = torch.exp(-(t**2) / (2 * sigma**2))
        k1 = k1 / k1.sum()
        kernel = (k1[:, None] * k1[None, :]).expand(3, 1, 3, 3)
        blurred = nnf.conv2d(nnf.pad(x[blur], (1, 1, 1, 1), mode="replicate"), kernel, groups=3)
        x = x.clone()
        x[blur] = blurred
    x = x + torch.randn(x.shape, generator=gen) * u(0.0, 0.03, b, 1, 1, 1)
    return x.clamp(0.0, 1.0)


def mean_iou(segmenter: SegNetSegmenter | ClassicalSegmenter, data: PatchSet) -> float:
    """Mean instance IoU (:func:`score_segmentation`, slivers under 30 pixels left out) of a
    segmenter over a patch set."""
    scores = [
        score_segmentation(segmenter.segment(im), lab, _SCORE_MIN_AREA).mean_iou
        for im, lab in zip(data.images, data.labels, strict=True)
    ]
    return float(np.mean(scores))


def train_segnet(
    config: TrainConfig,
    data: PatchSet | None = None,
    *,
    validation: PatchSet | None = None,
    log: Callable[[str], None] | None = None,
) -> tuple[SegNet, TrainReport]:
    """Train a :class:`SegNet` on ``data`` (rendered with :func:`render_patches` from
    ``config.seed`` when not given; set ``MUJOCO_GL`` first). Sets torch's thread count to
    ``config.threads`` and seeds torch's global generator. Returns the network (eval mode) and
    a :class:`TrainReport` (IoUs on ``validation`` when given)."""
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    t0 = time.perf_counter()
    if data is None:
        data = render_patches(
            config.frames,
            config.seed,
            config.synthetic,
            plain_share=config.plain_share,
            plain_disturbed=config.plain_disturbed,
            seam=config.net.seam,
        )
    render_seconds = time.perf_counter() - t0
    rng = np.random.default_rng(config.seed + 1)
    gen = torch.Generator().manual_seed(config.seed + 2)
    net = SegNet(config.net)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    n = len(data)
    steps_per_epoch = max(1, int(np.ceil(n / config.batch)))
    total = steps_per_epoch * config.epochs
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=total, eta_min=config.final_lr)
    weights = torch.tensor(config.class_weights, dtype=torch.float32)
    side = data.images.shape[1]
    c = config.crop
    losses: list[float] = []
    t1 = time.perf_counter()
    net.train()
    for epoch in range(config.epochs):
        order = rng.permutation(n)
        epoch_loss = 0.0
        for s in range(steps_per_epoch):
            idx = order[s * config.batch : (s + 1) * config.batch]
            if len(idx) == 0:
                continue
            r0 = rng.integers(0, side - c + 1, len(idx))
            c0 = rng.integers(0, side - c + 1, len(idx))
            ims = np.stack([data.images[i, r : r + c, q : q + c] for i, r, q in zip(idx, r0, c0, strict=True)])
            tgs = np.stack([data.targets[i, r : r + c, q : q + c] for i, r, q in zip(idx, r0, c0, strict=True)])
            x = augment(patch_tensor(ims), gen)
            y = torch.from_numpy(tgs.astype(np.int64))
            loss = nnf.cross_entropy(net(x), y, weight=weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            epoch_loss += loss.item() * len(idx)
        losses.append(epoch_loss / n)
        if log is not None:
            log(f"epoch {epoch + 1}/{config.epochs} loss {losses[-1]:.4f} ({time.perf_counter() - t1:.0f} s)")
    train_seconds = time.perf_counter() - t1
    net.eval()
    val_iou = classical_iou = float("nan")
    if validation is not None and len(validation):
        val_iou = mean_iou(SegNetSegmenter(net), validation)
        classical_iou = mean_iou(ClassicalSegmenter(), validation)
    return net, TrainReport(tuple(losses), render_seconds, train_seconds, val_iou, classical_iou)
