from __future__ import annotations

import numpy as np
import pytest

from jenga_core.sim.blocks import BlockId, BlockSpec, Position, TowerConfig, TowerSpec


def test_same_seed_same_tower_and_different_seed_differs() -> None:
    assert TowerSpec.sample(3) == TowerSpec.sample(3)
    assert TowerSpec.sample(3).blocks != TowerSpec.sample(4).blocks


def test_blocks_follow_the_measured_spread() -> None:
    blocks = [b for seed in range(20) for b in TowerSpec.sample(seed).blocks]
    heights = np.array([b.height for b in blocks])
    masses = np.array([b.mass for b in blocks])
    lengths = np.array([b.length for b in blocks])
    assert len(blocks) == 20 * 54
    assert heights.min() >= 0.0145 and heights.max() <= 0.0152
    assert abs(heights.mean() - 0.01484) < 0.00002
    assert abs(heights.std() - 0.000175) < 0.00002
    assert abs(masses.mean() - 0.01927) < 0.0002
    assert abs(lengths.mean() - 0.07503) < 0.00003


def test_playable_blocks_exclude_the_top_three_layers() -> None:
    spec = TowerSpec.sample(0)
    playable = spec.playable_blocks()
    assert len(playable) == 45
    assert max(b.layer for b in playable) == 14
    assert spec.layers == 18


def test_block_names_round_trip_and_bad_names_fail() -> None:
    block = BlockId(5, Position.MIDDLE)
    assert str(block) == "L05M"
    assert BlockId.parse("L05M") == block
    assert BlockId.parse("5, middle") == block
    assert BlockId.from_index(block.index) == block
    with pytest.raises(ValueError, match="position letter"):
        BlockId.parse("L05X")
    with pytest.raises(ValueError, match="cannot parse"):
        BlockId.parse("middle")


def _spec_with_heights(rows: list[tuple[float, float, float]]) -> TowerSpec:
    blocks = tuple(BlockSpec(0.075, 0.025, h, 0.019) for row in rows for h in row)
    return TowerSpec(seed=-1, blocks=blocks, config=TowerConfig(layers=len(rows)))


def test_support_clearance_geometry() -> None:
    mm = 0.001
    spec = _spec_with_heights(
        [
            (15 * mm, 14.8 * mm, 15 * mm),
            (14.8 * mm, 15 * mm, 14.9 * mm),
            (14.6 * mm, 14.9 * mm, 15 * mm),
            (15 * mm, 15 * mm, 15 * mm),
        ]
    )
    clearance = spec.support_clearance()
    # A low middle block is the free one; the outer two carry the layer above.
    assert clearance[0] == pytest.approx([0.0, 0.2 * mm, 0.0], abs=1e-9)
    # A high middle block carries the layer above alone: both outer blocks are free.
    assert clearance[1] == pytest.approx([0.2 * mm, 0.0, 0.1 * mm], abs=1e-9)
    # A middle block between its neighbours carries the plate with the higher one; the lower
    # one lies 0.2 mm under that line extended (14.9 - 0.1 = 14.8 mm above 14.6 mm).
    assert clearance[2] == pytest.approx([0.2 * mm, 0.0, 0.0], abs=1e-9)
    assert np.isnan(clearance[3]).all()
