from __future__ import annotations

import numpy as np

from jenga_core.game.termination import TerminationConfig, check
from jenga_core.primitives.extract import ExtractConfig, TopLayout, extract_place, protrusion
from jenga_core.primitives.push import ConstantPush, push
from jenga_core.primitives.records import ExtractionEnd, PushEnd
from jenga_core.sim.blocks import Position
from tests.conftest import SettledTower


def test_a_pushed_out_block_is_extracted_and_placed_on_top(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = tower.loose_block()
    config = ExtractConfig()
    record = push(sim, block, ConstantPush(), extract_displacement=config.trigger_displacement)
    assert record.end == PushEnd.EXTRACTABLE
    assert protrusion(sim, block) >= config.min_protrusion
    layout = TopLayout(first_layer=sim.spec.layers)
    top_before = max(sim.block_positions()[:, 2])
    result = extract_place(sim, block, layout, np.random.default_rng(0), config)
    assert result.end == ExtractionEnd.PLACED, result
    assert result.slot is not None and result.slot[0] == sim.spec.layers
    assert layout.occupied == {result.slot: block.index}
    pose = sim.block_pose(block)
    assert pose.position[2] > top_before + 0.01
    # Layer 18 is even: its blocks lie along x.
    assert abs(pose.yaw) < 0.05
    assert result.placement_error < 0.003
    assert check(sim, TerminationConfig()) is None
    assert sim.tower_perturbation(exclude=block) < 0.001


def test_a_block_still_inside_is_not_extracted(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = tower.loose_block()
    before = sim.block_positions()
    result = extract_place(sim, block, TopLayout(first_layer=18), np.random.default_rng(0))
    assert result.end == ExtractionEnd.NOT_EXTRACTABLE
    np.testing.assert_allclose(sim.block_positions(), before, atol=1e-9)


def test_top_layout_fills_a_layer_then_starts_the_next() -> None:
    layout = TopLayout(first_layer=18)
    assert layout.free_slots() == [(18, 0), (18, 1), (18, 2)]
    layout.occupied[(18, int(Position.MIDDLE))] = 4
    assert layout.free_slots() == [(18, 0), (18, 2)]
    layout.occupied[(18, 0)] = 5
    layout.occupied[(18, 2)] = 6
    assert layout.current_layer() == 19
    assert layout.free_slots() == [(19, 0), (19, 1), (19, 2)]
