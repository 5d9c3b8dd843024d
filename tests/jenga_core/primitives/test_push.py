from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from jenga_core.game.exploration import RandomPushPolicy
from jenga_core.game.movability import break_free_force
from jenga_core.primitives.push import ConstantPush, PushConfig, PushObservation, push
from jenga_core.primitives.records import PushEnd
from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.tower import TowerSim
from tests.conftest import SettledTower

FINGER_FRICTION = 0.42


def test_a_loose_block_follows_the_finger_with_low_force(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = tower.loose_block()
    record = push(sim, block, ConstantPush(), goal_displacement=0.02)
    assert record.end == PushEnd.GOAL
    assert record.displacement >= 0.02
    forces = np.hypot(record.states()[:, 4], record.states()[:, 5])
    assert record.max_force < 0.5
    assert np.median(forces[3:]) < 0.25
    # Once touched, the block keeps up with the finger: the finger's travel exceeds the block's
    # displacement by the standoff it crossed before contact and at most a few millimetres more.
    finger_travel = record.next_states()[-1, 7] - record.states()[0, 7]
    assert finger_travel - record.displacement < PushConfig().standoff + 0.003
    assert sim.tower_perturbation(exclude=block) < 0.0005


def test_a_stuck_low_block_stops_at_the_force_limit_with_the_tower_standing(tower: SettledTower) -> None:
    sim = tower.fresh()
    stuck = tower.stuck_blocks(range(4), min_load=2.0)
    assert stuck, "tower 0 has loaded blocks in its bottom layers"
    block = stuck[0]
    config = PushConfig()
    record = push(sim, block, ConstantPush(), config)
    assert record.end == PushEnd.FORCE_LIMIT
    assert record.displacement < 0.001
    forces = np.hypot(record.next_states()[:, 4], record.next_states()[:, 5])
    assert forces[-1] > config.force_limit
    assert np.all(np.diff(forces[forces > 0.05]) > -0.05), "force climbs"
    sim.step_for(0.5)
    assert sim.tower_perturbation(exclude=block) < 0.0003
    assert sim.tower_tilt() < np.deg2rad(0.1)


def test_the_finger_force_stays_inside_its_friction_cone(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = tower.loose_block()
    worst = 0.0
    samples = 0

    @dataclass
    class Angled:
        phi: float

        def start(self, block: BlockId) -> float:
            return 0.004

        def act(self, obs: PushObservation) -> np.ndarray:
            nonlocal worst, samples
            for other, _frame, force in sim.finger_contacts():
                if other >= 0 and force[0] > 0.02:
                    worst = max(worst, float(np.hypot(force[1], force[2]) / force[0]))
                    samples += 1
            return np.array([self.phi, 0.004, 0.0])

    push(sim, block, Angled(0.3), goal_displacement=0.015)
    assert samples > 5
    assert worst <= FINGER_FRICTION * 1.02


def test_stuck_blocks_resist_less_the_higher_they_sit(tower: SettledTower) -> None:
    low = tower.stuck_blocks(range(0, 4), min_load=1.0)[:3]
    high = tower.stuck_blocks(range(9, 13), min_load=0.3)[:3]
    assert len(low) >= 2 and len(high) >= 2

    def resistance(blocks: list[BlockId]) -> float:
        forces = []
        for block in blocks:
            forces.append(break_free_force(tower.fresh(), block))
        return float(np.mean(forces))

    low_force, high_force = resistance(low), resistance(high)
    assert low_force > 1.5 * high_force


def test_the_same_seed_gives_the_same_push_sample_for_sample() -> None:
    spec = TowerSpec.sample(5)
    block = BlockId(2, Position.MIDDLE)
    runs = []
    for _ in range(2):
        sim = TowerSim(spec)
        runs.append(push(sim, block, RandomPushPolicy(np.random.default_rng(9)), goal_displacement=0.01))
    a, b = runs
    assert len(a.samples) == len(b.samples) > 0
    np.testing.assert_array_equal(a.states(), b.states())
    np.testing.assert_array_equal(a.actions(), b.actions())
    np.testing.assert_array_equal(a.next_states(), b.next_states())


def test_samples_chain_and_have_the_paper_shapes(tower: SettledTower) -> None:
    record = push(tower.fresh(), tower.loose_block(), ConstantPush(), goal_displacement=0.005)
    states, actions, nxt = record.states(), record.actions(), record.next_states()
    assert states.shape[1] == 9 and actions.shape[1] == 3 and nxt.shape == states.shape
    np.testing.assert_array_equal(states[1:], nxt[:-1])
    # The finger advances 1 mm a sample along the push axis (J_x).
    np.testing.assert_allclose(np.diff(actions[:, 0]), 0.0)
    assert 0.0009 < np.median(np.diff(nxt[:, 7])) < 0.0011


def test_a_push_goes_at_most_45_mm(tower: SettledTower) -> None:
    record = push(tower.fresh(), tower.loose_block(), ConstantPush())
    assert record.end == PushEnd.MAX_DISTANCE
    assert len(record.samples) == 45


def test_the_policy_can_retract(tower: SettledTower) -> None:
    @dataclass
    class RetractAtThree:
        def start(self, block: BlockId) -> float:
            return 0.0

        def act(self, obs: PushObservation) -> np.ndarray:
            return np.array([0.0, 0.0, 1.0 if obs.step == 3 else 0.0])

    record = push(tower.fresh(), tower.loose_block(), RetractAtThree())
    assert record.end == PushEnd.RETRACT
    assert len(record.samples) == 3


def test_a_non_finite_action_is_refused(tower: SettledTower) -> None:
    @dataclass
    class Broken:
        def start(self, block: BlockId) -> float:
            return 0.0

        def act(self, obs: PushObservation) -> np.ndarray:
            return np.array([np.nan, 0.0, 0.0]) if obs.step > 0 else np.zeros(3)

    with pytest.raises(ValueError, match="non-finite"):
        push(tower.fresh(), tower.loose_block(), Broken())
    with pytest.raises(ValueError, match="no block L20M"):
        push(tower.fresh(), BlockId(20, Position.MIDDLE), Broken())


def test_force_limit_is_configurable(tower: SettledTower) -> None:
    stuck = tower.stuck_blocks(range(4), min_load=2.0)[0]
    soft = push(tower.fresh(), stuck, ConstantPush(), replace(PushConfig(), force_limit=0.6))
    assert soft.end == PushEnd.FORCE_LIMIT
    assert 0.6 < soft.max_force < 1.2


def test_a_push_that_drags_the_top_section_stops_on_the_perturbation_rise(tower: SettledTower) -> None:
    # L13L of tower 0 carries 0.57 N: pushed straight it comes out at 0.8 N, under the force
    # limit, dragging the four layers above it by about 11 mm
    block = BlockId(13, Position.LEFT)
    assert 0.3 < tower.loads[block.index] < 1.0

    def above_moved(sim: TowerSim) -> float:
        return float(sim.block_displacements()[3 * (block.layer + 1) :].max())

    sim = tower.fresh()
    free = push(sim, block, ConstantPush(), extract_displacement=0.034)
    dragged = above_moved(sim)
    assert free.end == PushEnd.EXTRACTABLE and free.max_force < PushConfig().force_limit
    assert dragged > 0.008, "without the stop the top section goes with the block"

    sim = tower.fresh()
    watched = push(sim, block, ConstantPush(), PushConfig(max_perturbation_rise=0.0006), extract_displacement=0.034)
    assert watched.end == PushEnd.PERTURBATION
    p0 = watched.samples[0].state[6]
    assert watched.samples[-1].next_state[6] - p0 > 0.0006
    assert watched.samples[-2].next_state[6] - p0 <= 0.0006, "it stopped at the first sample past the limit"
    assert above_moved(sim) < 0.35 * dragged
    assert watched.displacement < 0.01


def test_the_perturbation_stop_leaves_loose_and_stuck_blocks_alone(tower: SettledTower) -> None:
    config = PushConfig(max_perturbation_rise=0.0006)
    loose = push(tower.fresh(), tower.loose_block(), ConstantPush(), config, extract_displacement=0.034)
    assert loose.end == PushEnd.EXTRACTABLE
    stuck = push(tower.fresh(), tower.stuck_blocks(range(2, 6))[0], ConstantPush(), config)
    assert stuck.end == PushEnd.FORCE_LIMIT
    with pytest.raises(ValueError, match="max_perturbation_rise"):
        PushConfig(max_perturbation_rise=0.0)
