"""A small learned segmenter: a compact U-Net that labels every pixel of a patch as background,
block interior or seam between blocks, and instances split from it.

The network (:class:`SegNet`, 89k parameters with the default channels, a 381 KB file) maps a patch
(1, 3, h, w) to class logits (1, 3, h, w) with ``h`` and ``w`` multiples of 8 (the paper's 280
is). Classes: ``BACKGROUND`` (0), ``INTERIOR`` (1, a block's pixel away from any other block) and
``SEAM`` (2, a block's pixel within ``seam`` pixels of another block's). Instances
(:class:`SegNetSegmenter`) are the 4-connected components of the interior class, grown back over
the seam pixels (each foreground pixel to the nearest component; a watershed on the seam
probability is the alternative), never into the background.

Weights are stored as an ``.npz`` of the ``state_dict`` arrays with a JSON ``metadata`` entry
(format version, kind, architecture and how it was trained), read with ``allow_pickle=False``:
:func:`save_segnet` / :func:`load_segnet`. Trained by :mod:`jenga_core.perception.train_segnet`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from jenga_core.models.model_file import read_model_file, write_model_file
from jenga_core.sim.images import RGB_CHANNELS, RGB_NDIM

BACKGROUND, INTERIOR, SEAM = 0, 1, 2
N_CLASSES = 3
SEGNET_KIND = "segnet"
SEGNET_FORMAT_VERSION = 1
_MIN_LEVELS = 2
"""Fewest resolution levels of the U-Net (full resolution and one halving), a count."""
_PATCH_BATCH_NDIM = RGB_NDIM + 1
"""Axes of a batch of patches (b, h, w, channels), a count."""


@dataclass(frozen=True)
class SegNetConfig:
    """The network's shape: channels per level, full resolution first (``len(channels)`` levels,
    each halving the resolution of the one before), and the seam half-width its targets used
    (pixels)."""

    channels: tuple[int, ...] = (8, 16, 32, 64)
    seam: int = 1

    def __post_init__(self) -> None:
        if len(self.channels) < _MIN_LEVELS or min(self.channels) < 1:
            raise ValueError(f"channels needs at least two positive levels, got {self.channels}")
        if self.seam < 1:
            raise ValueError(f"seam must be at least one pixel, got {self.seam}")

    @property
    def multiple(self) -> int:
        """Patch sides must be multiples of this (pixels)."""
        return int(2 ** (len(self.channels) - 1))


@dataclass(frozen=True)
class SegNetSegmenterConfig:
    """How instances are made from the class map: interior components under ``min_marker``
    pixels seed nothing; instances under ``min_area`` pixels are dropped (pixels)."""

    min_marker: int = 8
    min_area: int = 20
    grow: str = "nearest"
    """How markers grow over the seam: ``nearest`` (each pixel to the nearest marker) or
    ``watershed`` (on the seam probability)."""

    def __post_init__(self) -> None:
        if self.grow not in ("nearest", "watershed"):
            raise ValueError(f"grow must be 'nearest' or 'watershed', got {self.grow!r}")
        if self.min_marker < 1 or self.min_area < 0:
            raise ValueError(f"min_marker >= 1 and min_area >= 0 required, got {self.min_marker}, {self.min_area}")


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class SegNet(nn.Module):
    """A compact U-Net with additive skips: an encoder of two 3x3 convolutions a level (max-pool
    between levels) and a decoder that upsamples (nearest), projects to the level's channels
    (1x1), adds the encoder's features and refines (one 3x3 convolution). Input: float32
    (b, 3, h, w), RGB scaled to [0, 1]; output: logits (b, 3, h, w)."""

    def __init__(self, config: SegNetConfig | None = None) -> None:
        super().__init__()
        self.config = config or SegNetConfig()
        ch = self.config.channels
        self.encoders = nn.ModuleList([_block(3 if i == 0 else ch[i - 1], c) for i, c in enumerate(ch)])
        self.lateral = nn.ModuleList([nn.Conv2d(ch[i + 1], ch[i], 1) for i in range(len(ch) - 1)])
        self.refine = nn.ModuleList(
            [
                nn.Sequential(nn.Conv2d(c, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True))
                for c in ch[:-1]
            ]
        )
        self.head = nn.Conv2d(ch[0], N_CLASSES, 1)
        self.pool = nn.MaxPool2d(2)
        self.up = nn.Upsample(scale_factor=2, mode="nearest")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feats: list[torch.Tensor] = []
        for i, enc in enumerate(self.encoders):
            x = enc(x if i == 0 else self.pool(x))
            feats.append(x)
        for i in range(len(feats) - 2, -1, -1):
            x = self.refine[i](self.lateral[i](self.up(x)) + feats[i])
        out: torch.Tensor = self.head(x)
        return out


def patch_tensor(patches: np.ndarray) -> torch.Tensor:
    """Patches (b, h, w, 3) or (h, w, 3) uint8 RGB -> float32 (b, 3, h, w) in [0, 1]."""
    arr = np.asarray(patches)
    if arr.ndim == RGB_NDIM:
        arr = arr[None]
    if arr.ndim != _PATCH_BATCH_NDIM or arr.shape[-1] != RGB_CHANNELS:
        raise ValueError(f"patches must be (b, h, w, 3) or (h, w, 3) RGB, got shape {arr.shape}")
    return torch.from_numpy(np.ascontiguousarray(arr.transpose(0, 3, 1, 2))).float().div_(255.0)


def seam_targets(labels: np.ndarray, seam: int = 1) -> np.ndarray:
    """Per-pixel classes (h, w) uint8 of instance labels (h, w) int (0 background): ``SEAM`` where a
    block's pixel lies within ``seam`` pixels (square neighbourhood) of another block's pixel,
    ``INTERIOR`` for its other pixels, ``BACKGROUND`` off the blocks."""
    lab = np.asarray(labels).astype(np.int32)
    k = np.ones((2 * seam + 1, 2 * seam + 1), np.uint8)
    # Another block nearby <=> the neighbourhood's max or (non-zero) min label differs from ours.
    big = np.where(lab > 0, lab, np.iinfo(np.int32).max // 2).astype(np.float32)
    hi = cv2.dilate(lab.astype(np.float32), k)
    lo = cv2.erode(big, k)
    out = np.where(lab > 0, INTERIOR, BACKGROUND).astype(np.uint8)
    out[(lab > 0) & ((hi != lab) | (lo != lab))] = SEAM
    return out


def _grow_nearest(markers: np.ndarray, fg: np.ndarray) -> np.ndarray:
    """Every foreground pixel takes the label of the nearest marker pixel (Euclidean, exact)."""
    seeds = markers > 0
    if not seeds.any():
        return np.zeros_like(markers)
    _, nearest = cv2.distanceTransformWithLabels(
        (~seeds).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE, labelType=cv2.DIST_LABEL_PIXEL
    )
    # DIST_LABEL_PIXEL numbers the zero (seed) pixels 1, 2, ... in row-major order.
    out = markers[seeds][nearest.astype(np.int64) - 1].astype(np.int32)
    out[~fg] = 0
    return out


def _grow_watershed(markers: np.ndarray, fg: np.ndarray, seam_prob: np.ndarray, bg_label: int) -> np.ndarray:
    """A watershed of the markers on the seam probability, never into the background; its lines
    join the neighbouring instance with the highest label."""
    markers = markers.copy()
    markers[~fg] = bg_label
    relief = np.clip(seam_prob * 255.0, 0, 255).astype(np.uint8)
    cv2.watershed(cv2.cvtColor(relief, cv2.COLOR_GRAY2BGR), markers)
    lines = markers < 0
    markers[(markers == bg_label) | ~fg] = 0
    markers[lines] = 0
    if lines.any():
        grown = cv2.dilate(markers.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
        markers[lines & fg] = grown[lines & fg]
    return markers


def instances_from_classes(classes: np.ndarray, seam_prob: np.ndarray, config: SegNetSegmenterConfig) -> np.ndarray:
    """Instance labels (h, w) int32 from per-pixel classes (h, w) and the seam probability (h, w)
    in [0, 1]: interior components as markers, grown over the seam (``config.grow``)."""
    fg = classes != BACKGROUND
    interior = (classes == INTERIOR).astype(np.uint8)
    n, markers, stats, _ = cv2.connectedComponentsWithStats(interior, connectivity=4)
    if n <= 1:
        return np.zeros(classes.shape, np.int32)
    small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < config.min_marker)
    markers = markers.astype(np.int32)
    markers[np.isin(markers, small)] = 0
    if config.grow == "nearest":
        markers = _grow_nearest(markers, fg)
    else:
        markers = _grow_watershed(markers, fg, seam_prob, bg_label=n)
    counts = np.bincount(markers.ravel())
    drop = counts < config.min_area
    drop[0] = False
    markers[drop[markers]] = 0
    kept = np.unique(markers[markers > 0])
    lut = np.zeros(len(counts), np.int32)
    lut[kept] = np.arange(1, len(kept) + 1, dtype=np.int32)
    out: np.ndarray = lut[markers]
    return out


class SegNetSegmenter:
    """The learned :class:`~jenga_core.perception.segment.Segmenter`: :class:`SegNet` classes, then
    instances (:func:`instances_from_classes`). The network is put in eval mode; inference runs
    under ``torch.inference_mode`` on the threads torch is set to use (the caller's choice, e.g.
    ``torch.set_num_threads(1)``). Not thread-safe (one network, shared buffers)."""

    def __init__(self, net: SegNet, config: SegNetSegmenterConfig | None = None) -> None:
        self.net = net.eval().to(memory_format=torch.channels_last)  # type: ignore[call-overload]  # torch accepts memory_format; its stubs omit it
        self.config = config or SegNetSegmenterConfig()

    def probabilities(self, patch: np.ndarray) -> np.ndarray:
        """Class probabilities (3, h, w) float32 of a patch (h, w, 3) uint8 RGB, sides multiples of
        :attr:`SegNetConfig.multiple`."""
        m = self.net.config.multiple
        if patch.ndim != RGB_NDIM or patch.shape[0] % m or patch.shape[1] % m:
            raise ValueError(f"patch must be (h, w, 3) with h, w multiples of {m}, got {patch.shape}")
        with torch.inference_mode():
            logits = self.net(patch_tensor(patch).contiguous(memory_format=torch.channels_last))
            return torch.softmax(logits, dim=1)[0].numpy()

    def segment(self, patch: np.ndarray) -> np.ndarray:
        """Instance labels (h, w) int32 of a patch (h, w, 3) uint8 RGB: 0 background, 1..n blocks."""
        prob = self.probabilities(patch)
        return instances_from_classes(prob.argmax(axis=0), prob[SEAM], self.config)


def save_segnet(path: Path | str, net: SegNet, training: Mapping[str, Any] | None = None) -> None:
    """Write ``net``'s weights (every ``state_dict`` entry, float32/int64 arrays) and metadata
    (format version, kind, :class:`SegNetConfig`, and ``training``: JSON-able facts of how it
    was made) to an ``.npz`` (:func:`~jenga_core.models.model_file.write_model_file`). Nothing
    is pickled."""
    arrays = {f"w:{k}": v.detach().cpu().numpy() for k, v in net.state_dict().items()}
    meta = {"config": asdict(net.config), "training": dict(training or {})}
    write_model_file(Path(path), SEGNET_KIND, SEGNET_FORMAT_VERSION, meta, arrays, kind_key="kind", fields=False)


def read_segnet_metadata(path: Path | str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata and weight arrays of a file written by :func:`save_segnet`. Raises ValueError
    on an unreadable file, missing or corrupt metadata, another kind or another format version."""
    return read_model_file(Path(path), SEGNET_KIND, SEGNET_FORMAT_VERSION, "SegNet", kind_key="kind", fields=False)


def load_segnet(path: Path | str) -> tuple[SegNet, dict[str, Any]]:
    """The network stored in ``path`` (in eval mode) and the file's metadata. Raises ValueError on
    a file :func:`read_segnet_metadata` refuses or whose weights do not fit the stated network."""
    meta, arrays = read_segnet_metadata(path)
    try:
        cfg = meta["config"]
        config = SegNetConfig(channels=tuple(int(c) for c in cfg["channels"]), seam=int(cfg["seam"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: bad SegNet config in metadata ({exc})") from exc
    net = SegNet(config)
    state = {k[2:]: torch.from_numpy(v.copy()) for k, v in arrays.items() if k.startswith("w:")}
    try:
        net.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"{path}: weights do not fit the SegNet it describes ({exc})") from exc
    return net.eval(), meta
