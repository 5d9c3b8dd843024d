"""Block and tower specifications: what a tower is made of, sampled from measured real blocks.

A tower spec is pure data (no MuJoCo): every block's sampled dimensions and mass, enough to
rebuild the tower exactly. Units are SI: metres and kilograms.

Frames: the world z axis points up, the table top is z = 0. Layer 0 is the bottom layer.
Even layers lie with their long axis along world x, their three blocks side by side along
world y; odd layers are turned by 90 degrees (long axis along y, side by side along x).
A block is named by ``BlockId(layer, position)`` where ``position`` is ``LEFT``, ``MIDDLE`` or
``RIGHT``: left is the block at the negative end of the side-by-side axis.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

_MIN_NAME_LENGTH = 3
"""Characters of the shortest block name (``L5M``: ``L``, a layer number, a position letter)."""


class Position(enum.IntEnum):
    """Where a block sits in its layer, along the layer's side-by-side axis."""

    LEFT = 0
    MIDDLE = 1
    RIGHT = 2


@dataclass(frozen=True, order=True)
class BlockId:
    """A block's name: its layer (0 = bottom) and its position in the layer."""

    layer: int
    position: Position

    def __str__(self) -> str:
        return f"L{self.layer:02d}{self.position.name[0]}"

    @property
    def index(self) -> int:
        """Index of this block among the tower's blocks, layer-major."""
        return 3 * self.layer + int(self.position)

    @staticmethod
    def from_index(index: int) -> BlockId:
        return BlockId(index // 3, Position(index % 3))

    @staticmethod
    def parse(text: str) -> BlockId:
        """Parse ``"L05M"`` (or ``"5,middle"``) into a block id."""
        text = text.strip()
        if "," in text:
            layer_text, pos_text = text.split(",", 1)
            return BlockId(int(layer_text), Position[pos_text.strip().upper()])
        if len(text) < _MIN_NAME_LENGTH or text[0].upper() != "L":
            raise ValueError(f"cannot parse block name {text!r}; expected e.g. 'L05M' or '5,middle'")
        letter = text[-1].upper()
        by_letter = {p.name[0]: p for p in Position}
        if letter not in by_letter:
            raise ValueError(f"unknown position letter {letter!r} in {text!r}; use L, M or R")
        return BlockId(int(text[1:-1]), by_letter[letter])


@dataclass(frozen=True)
class Spread:
    """A normal distribution clipped to a measured range."""

    mean: float
    sd: float
    low: float
    high: float

    def sample(self, rng: np.random.Generator, size: int) -> np.ndarray:
        return np.clip(rng.normal(self.mean, self.sd, size), self.low, self.high)


@dataclass(frozen=True)
class BlockSpread:
    """Measured spread of real Jenga blocks (54 blocks; jenga_core/DECISIONS.md, "Real blocks"), in
    metres and kilograms."""

    length: Spread = Spread(0.07503, 0.00028, 0.0744, 0.0757)
    width: Spread = Spread(0.02493, 0.000245, 0.02405, 0.02535)
    height: Spread = Spread(0.01484, 0.000175, 0.0145, 0.0152)
    mass: Spread = Spread(0.01927, 0.00141, 0.0159, 0.0230)


@dataclass(frozen=True)
class BlockSpec:
    """One block's sampled size (metres) and mass (kilograms).

    ``length`` is along the block's long axis, ``width`` across it in the layer's plane,
    ``height`` vertical.
    """

    length: float
    width: float
    height: float
    mass: float


@dataclass(frozen=True)
class TowerConfig:
    """How a tower is generated."""

    layers: int = 18
    untouchable_top_layers: int = 3
    side_gap: float = 0.0002
    """Gap between neighbouring blocks of a layer, metres."""
    spread: BlockSpread = field(default_factory=BlockSpread)


@dataclass(frozen=True)
class TowerSpec:
    """A tower: its seed and every block's spec, layer-major (``blocks[BlockId.index]``)."""

    seed: int
    blocks: tuple[BlockSpec, ...]
    config: TowerConfig

    @property
    def layers(self) -> int:
        return len(self.blocks) // 3

    def block(self, block: BlockId) -> BlockSpec:
        return self.blocks[block.index]

    def playable_blocks(self) -> list[BlockId]:
        """Blocks the rules allow the robot to touch: all but the top untouchable layers."""
        n = self.layers - self.config.untouchable_top_layers
        return [BlockId(layer, pos) for layer in range(n) for pos in Position]

    @staticmethod
    def sample(seed: int, config: TowerConfig | None = None) -> TowerSpec:
        """Draw a tower's blocks from the measured spread; the same seed gives the same tower."""
        config = config or TowerConfig()
        rng = np.random.default_rng(seed)
        n = 3 * config.layers
        s = config.spread
        lengths = s.length.sample(rng, n)
        widths = s.width.sample(rng, n)
        heights = s.height.sample(rng, n)
        masses = s.mass.sample(rng, n)
        blocks = tuple(
            BlockSpec(float(lengths[i]), float(widths[i]), float(heights[i]), float(masses[i])) for i in range(n)
        )
        return TowerSpec(seed=seed, blocks=blocks, config=config)

    def support_clearance(self) -> np.ndarray:
        """Geometric analysis of which blocks should carry no load, for analysis and tests only.

        For each block, the gap (metres) between its top and the underside of the layer above,
        if the layer above were a rigid plate, loaded at its centre, resting on three parallel
        supports of heights ``t_left, t_mid, t_right`` (the middle one centred):

        - middle below the line through the outer two: the plate rests on the outer two and
          the middle's gap is its depth below their line;
        - middle the highest: the plate balances on it and both outer blocks are free, each
          by its depth below the middle;
        - otherwise the plate rests on the middle and the higher outer block, and the lower
          outer block's gap is its depth below that line extended.

        The physics never reads this; looseness comes from contact. Returns an array of
        shape (layers, 3); the top layer (nothing above) is NaN.
        """
        heights = np.array([b.height for b in self.blocks]).reshape(self.layers, 3)
        out = np.full((self.layers, 3), np.nan)
        for layer in range(self.layers - 1):
            t_left, t_mid, t_right = heights[layer]
            row = np.zeros(3)
            if t_mid < 0.5 * (t_left + t_right):
                row[1] = 0.5 * (t_left + t_right) - t_mid
            elif t_mid >= max(t_left, t_right):
                row[0] = t_mid - t_left
                row[2] = t_mid - t_right
            else:
                low, high = (0, 2) if t_left < t_right else (2, 0)
                row[low] = (2.0 * t_mid - heights[layer, high]) - heights[layer, low]
            out[layer] = row
        return out
