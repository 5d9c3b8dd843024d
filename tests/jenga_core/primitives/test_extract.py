from __future__ import annotations

import numpy as np
import pytest

from jenga_core.game.termination import TerminationConfig, check
from jenga_core.primitives.extract import ExtractConfig, TopLayout, extract_place, protrusion
from jenga_core.primitives.push import ConstantPush, push
from jenga_core.primitives.records import ExtractionEnd, PushEnd
from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.settle import SettleConfig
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


def test_protrusion_is_measured_along_the_block_from_its_slot(tower: SettledTower) -> None:
    # a side block 34 mm out of its slot, turned 12 degrees by an off-centre push: along its own
    # turned axis its far end reads well short of the footprint's edge plus 30 mm
    sim = tower.fresh()
    block = BlockId(6, Position.LEFT)
    rest = sim.block_pose(block)
    yaw0 = rest.yaw
    axis = np.array([np.cos(yaw0), np.sin(yaw0), 0.0])
    turned = yaw0 + np.deg2rad(12.0)
    quat = np.array([np.cos(turned / 2), 0.0, 0.0, np.sin(turned / 2)])
    sim.teleport_block(block, rest.position + 0.034 * axis, quat)
    assert protrusion(sim, block) == pytest.approx(0.034, abs=0.001)
    pose = sim.block_pose(block)
    own_axis = np.array([np.cos(pose.yaw), np.sin(pose.yaw), 0.0])
    along_own_axis = float(pose.position @ own_axis) + sim.spec.block(block).length / 2 - 0.0376
    assert along_own_axis < ExtractConfig().min_protrusion, "the old measure refused this block"


def test_extract_place_lays_the_block_in_the_slot_it_is_given_and_judges_it_settled(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = tower.loose_block()
    settled = ExtractConfig(settle=SettleConfig())
    push(sim, block, ConstantPush(), extract_displacement=settled.trigger_displacement)
    layout = TopLayout(first_layer=sim.spec.layers)
    slot = (sim.spec.layers, int(Position.RIGHT))
    t0 = sim.time
    result = extract_place(sim, block, layout, np.random.default_rng(0), settled, slot=slot)
    assert result.end == ExtractionEnd.PLACED and result.slot == slot
    assert float(sim.block_speeds().max()) < SettleConfig().max_speed, "judged on a tower at rest"
    assert sim.time - t0 > ExtractConfig().settle_time
    with pytest.raises(ValueError, match="not a free top slot"):
        extract_place(sim, tower.loose_block(), layout, np.random.default_rng(0), settled, slot=slot)


def test_a_push_short_of_the_grasp_pushes_on_until_the_gripper_can_take_the_block(tower: SettledTower) -> None:
    trigger = ExtractConfig().trigger_displacement
    sim = tower.fresh()
    block = tower.loose_block()
    plain = push(sim, block, ConstantPush(), extract_displacement=trigger)
    assert plain.end == PushEnd.EXTRACTABLE and protrusion(sim, block) < 0.036
    sim = tower.fresh()
    further = push(sim, block, ConstantPush(), extract_displacement=trigger, min_protrusion=0.036)
    assert further.end == PushEnd.EXTRACTABLE
    assert protrusion(sim, block) >= 0.036 and further.displacement > plain.displacement + 0.001
    sim = tower.fresh()
    beyond = push(sim, block, ConstantPush(), extract_displacement=trigger, min_protrusion=0.06)
    assert beyond.end == PushEnd.MAX_DISTANCE, "not further than the push's travel"
