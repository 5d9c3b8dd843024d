"""The tower's nominal layout as perception knows it: where each block's slot is, from the spec alone.

Perception never reads the simulation's block poses; it knows the tower's design (a
:class:`~jenga_core.sim.blocks.TowerSpec`: every block's size, the side gap, the layer order)
and where the tower stands. A slot's *layer frame* has its origin at the slot's centre, x along
the block's long axis (the push direction), y = z cross x across the layer, z up; a block state
``(x, y, theta)`` is a translation (metres) and in-plane rotation (radians) in that frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from jenga_core.sim.blocks import BlockId, BlockSpec, Position, TowerSpec


@dataclass(frozen=True, eq=False)
class Slot:
    """A block's nominal pose: centre ``position`` (3,) metres world frame, ``yaw`` radians of its long
    axis about world z, and its size ``dims`` (length along the long axis, width, height; metres)."""

    block: BlockId
    position: np.ndarray
    yaw: float
    dims: BlockSpec

    @property
    def axis(self) -> np.ndarray:
        """The layer frame's x axis in the world, (3,)."""
        return np.array([np.cos(self.yaw), np.sin(self.yaw), 0.0])

    @property
    def lateral(self) -> np.ndarray:
        """The layer frame's y axis in the world, (3,)."""
        return np.array([-np.sin(self.yaw), np.cos(self.yaw), 0.0])

    def to_world(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Layer-frame states (n, 3) ``(x, y, theta)`` -> world centres (n, 3) metres and yaws (n,) radians."""
        s = np.atleast_2d(np.asarray(states, dtype=float))
        centres = self.position + s[:, :1] * self.axis + s[:, 1:2] * self.lateral
        return centres, self.yaw + s[:, 2]

    def to_layer(self, position: np.ndarray, yaw: float) -> np.ndarray:
        """A world pose (centre (3,) metres, yaw radians) -> its layer-frame state (3,) ``(x, y, theta)``."""
        d = np.asarray(position, dtype=float) - self.position
        theta = (yaw - self.yaw + np.pi) % (2 * np.pi) - np.pi
        # A block is symmetric under a half turn: take the rotation nearest to the slot's.
        if theta > np.pi / 2:
            theta -= np.pi
        elif theta < -np.pi / 2:
            theta += np.pi
        return np.array([d @ self.axis, d @ self.lateral, theta])


def nominal_slots(spec: TowerSpec, origin: tuple[float, float] = (0.0, 0.0)) -> list[Slot]:
    """Every block's slot, layer-major (``slots[BlockId.index]``), for a tower standing at ``origin``
    (x, y metres, world frame) on the table (z = 0), built as :mod:`jenga_core.sim.tower` builds it:
    even layers along world x, odd layers along y, neighbours ``side_gap`` apart, each layer on the
    tallest block of the layer below."""
    slots: list[Slot] = []
    base = 0.0
    gap = spec.config.side_gap
    for layer in range(spec.layers):
        ids = [BlockId(layer, p) for p in Position]
        dims = [spec.block(b) for b in ids]
        offsets = [-(dims[0].width / 2 + gap + dims[1].width / 2), 0.0, dims[1].width / 2 + gap + dims[2].width / 2]
        yaw = 0.0 if layer % 2 == 0 else np.pi / 2
        for block, dim, off in zip(ids, dims, offsets, strict=True):
            x, y = (0.0, off) if layer % 2 == 0 else (off, 0.0)
            centre = np.array([origin[0] + x, origin[1] + y, base + dim.height / 2])
            slots.append(Slot(block, centre, yaw, dim))
        base += max(d.height for d in dims)
    return slots


def tower_height(spec: TowerSpec) -> float:
    """Nominal height of the tower, metres."""
    return float(sum(max(spec.blocks[3 * layer + k].height for k in range(3)) for layer in range(spec.layers)))


def layout_centre(slots: Sequence[Slot]) -> np.ndarray:
    """The tower's axis point at mid-height (3,), metres world frame: the patch centre."""
    top = max(float(s.position[2] + s.dims.height / 2) for s in slots)
    xy = np.mean([s.position[:2] for s in slots], axis=0)
    return np.array([xy[0], xy[1], 0.5 * top])


_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def cuboid_corners(centres: np.ndarray, yaws: np.ndarray, dims: BlockSpec) -> np.ndarray:
    """The 8 corners (n, 8, 3), metres world frame, of blocks of size ``dims`` at centres (n, 3)
    with their long axis at ``yaws`` (n,) radians about world z."""
    centres = np.atleast_2d(np.asarray(centres, dtype=float))
    yaws = np.atleast_1d(np.asarray(yaws, dtype=float))
    half = 0.5 * np.array([dims.length, dims.width, dims.height])
    local = _SIGNS * half  # (8, 3)
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    x = c * local[None, :, 0] - s * local[None, :, 1]
    y = s * local[None, :, 0] + c * local[None, :, 1]
    z = np.broadcast_to(local[None, :, 2], x.shape)
    return centres[:, None, :] + np.stack([x, y, z], axis=2)


def rectangle_corners(states: np.ndarray, length: float, width: float) -> np.ndarray:
    """Footprint corners (n, 4, 2) in a layer frame of rectangles ``length`` x ``width`` at states (n, 3)."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    local = 0.5 * np.array([[-length, -width], [length, -width], [length, width], [-length, width]])
    c, sn = np.cos(s[:, 2])[:, None], np.sin(s[:, 2])[:, None]
    x = s[:, :1] + c * local[None, :, 0] - sn * local[None, :, 1]
    y = s[:, 1:2] + sn * local[None, :, 0] + c * local[None, :, 1]
    return np.stack([x, y], axis=2)
