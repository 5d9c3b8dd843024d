"""The tower belief: EM finds a layer's loose/stuck patterns on a toy problem, a push updates
its layer, and the belief chooser pushes likely-loose blocks first, keeps a layer's last support
and passes when nothing left is worth a push."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest

from jenga_core.experiments.summary import belief_calibration
from jenga_core.game.belief_choice import BeliefChoice, BeliefChoiceConfig, BeliefTracking
from jenga_core.game.choice import RandomChoice
from jenga_core.game.play import GameLoop, PlayConfig, PolicyController
from jenga_core.game.termination import Termination
from jenga_core.game.tower_belief import (
    PATTERNS,
    FitConfig,
    LayerObservation,
    LayerPatterns,
    TowerBelief,
    TowerLoad,
    layer_observations,
    push_outcome,
    push_risks,
)
from jenga_core.primitives.push import ConstantPush, PushPolicy, PushTap
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.sim.blocks import BlockId, Position, TowerSpec

LAYERS = 18
MIDDLE_LOOSE = 2  # index of the pattern (stuck, loose, stuck) in PATTERNS
SIDES_LOOSE = 5  # (loose, stuck, loose)


def push(block: BlockId, end: PushEnd, displacement: float = 0.0) -> PushRecord:
    return PushRecord(block.layer, int(block.position), end, (), displacement, 0.3, 0.0)


def toy_layers(rng: np.random.Generator, n: int, flip: float) -> list[LayerObservation]:
    """Layers whose pattern is (s, L, s) 60% and (L, s, L) 40% of the time, each position pushed
    with probability 0.7, the outcome flipped with probability ``flip``."""
    out = []
    for _ in range(n):
        pattern = PATTERNS[MIDDLE_LOOSE if rng.random() < 0.6 else SIDES_LOOSE]
        seen: list[bool | None] = []
        for flag in pattern:
            if rng.random() < 0.7:
                seen.append(bool(flag) != (rng.random() < flip))
            else:
                seen.append(None)
        out.append(LayerObservation(int(rng.integers(3, 18)), (seen[0], seen[1], seen[2])))
    return out


def test_em_recovers_the_patterns_of_a_toy_tower() -> None:
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(0), 600, 0.0), LAYERS, FitConfig(min_error=0.001))
    pooled = model.probs[1:].mean(axis=0)
    assert pooled[MIDDLE_LOOSE] == pytest.approx(0.6, abs=0.05)
    assert pooled[SIDES_LOOSE] == pytest.approx(0.4, abs=0.05)
    assert model.error == pytest.approx(0.001), "clean pushes: the error rate sits at its floor"
    assert model.layers_seen == 600 and model.pushes_seen > 1000
    # with flipped outcomes (one push a block cannot tell a flip from a rarer pattern) the two
    # patterns still hold most of the mass, in their order
    noisy = LayerPatterns.fit(toy_layers(np.random.default_rng(0), 600, 0.05), LAYERS).probs[1:].mean(axis=0)
    assert noisy[MIDDLE_LOOSE] > noisy[SIDES_LOOSE] > 0.25
    assert noisy[MIDDLE_LOOSE] + noisy[SIDES_LOOSE] > 0.8


def test_a_push_updates_the_other_blocks_of_its_layer() -> None:
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(1), 400, 0.02), LAYERS)
    spec = TowerSpec.sample(0)
    belief = TowerBelief(model, spec)
    before = belief.loose()
    left, middle, right = (BlockId(5, p) for p in Position)
    belief.observe(middle, push(middle, PushEnd.FORCE_LIMIT))
    after = belief.loose()
    assert after[middle.index] < 0.1 and after[left.index] > 0.9 and after[right.index] > 0.9
    assert before[left.index] < 0.6, "before the push a side is loose 40% of the time"
    np.testing.assert_array_equal(after[3 * 6 :], before[3 * 6 :], err_msg="other layers are untouched")
    assert np.isnan(after[3 * (LAYERS - 3) :]).all(), "the untouchable top has no belief"
    # a side's push teaches about the rest of its layer; once the layer is known, nothing more
    fresh = TowerBelief(model, spec)
    assert fresh.information(left) > 0.3  # nats: most of the layer's pattern
    assert belief.information(left) < fresh.information(left) / 2


def test_push_outcomes_and_layer_observations() -> None:
    b = BlockId(2, Position.LEFT)
    assert push_outcome(push(b, PushEnd.EXTRACTABLE, 0.034)) is True
    assert push_outcome(push(b, PushEnd.FORCE_LIMIT, 0.0005)) is False
    assert push_outcome(push(b, PushEnd.FORCE_LIMIT, 0.02)) is True
    assert push_outcome(push(b, PushEnd.RETRACT, 0.001)) is False
    assert push_outcome(push(b, PushEnd.NO_ACCESS)) is None
    records = [
        push(b, PushEnd.FORCE_LIMIT),
        push(b, PushEnd.EXTRACTABLE, 0.03),
        push(BlockId(2, Position.RIGHT), PushEnd.GOAL),
    ]
    (layer,) = layer_observations(records, [], LAYERS)
    assert layer == LayerObservation(LAYERS - 1 - 2, (False, None, True)), "a block's first push counts"
    # the load: each block from at or below a layer placed on top adds to it; one dropped from
    # above it takes from it
    top = BlockId(10, Position.MIDDLE)
    took = [
        ExtractionRecord(2, 0, ExtractionEnd.PLACED, (18, 0), 0.0, 0.0),
        ExtractionRecord(2, 2, ExtractionEnd.PLACED, (18, 1), 0.0, 0.0),
        ExtractionRecord(2, 1, ExtractionEnd.PLACED, (18, 2), 0.0, 0.0),
    ]
    later = [push(BlockId(2, Position(p)), PushEnd.EXTRACTABLE, 0.03) for p in (0, 2)]
    records = [*later, push(top, PushEnd.FORCE_LIMIT), push(BlockId(2, Position.MIDDLE), PushEnd.EXTRACTABLE, 0.03)]
    by_layer = {o.depth: o for o in layer_observations(records, took, LAYERS)}
    assert set(by_layer) == {(3 * (LAYERS - 1 - 2)) // 3, (3 * (LAYERS - 1 - 10) + 2) // 3}
    load = TowerLoad(LAYERS)
    load.took(took[0])
    load.took(ExtractionRecord(12, 0, ExtractionEnd.DROPPED, None, 0.0, float("nan")))
    load.took(ExtractionRecord(12, 1, ExtractionEnd.NOT_EXTRACTABLE, None, 0.0, float("nan")))
    assert load.above(2) == 3 * 15 + 1 - 1 and load.above(12) == 3 * 5 + 1 and load.above(1) == 3 * 16 - 1


def test_the_model_file_round_trips_and_refuses_other_files(tmp_path: Path) -> None:
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(2), 50, 0.0), LAYERS)
    back = LayerPatterns.load(model.save(tmp_path / "b.json"))
    np.testing.assert_array_equal(back.probs, model.probs)
    assert (back.error, back.band, back.config) == (model.error, model.band, model.config)
    (tmp_path / "x.json").write_text('{"format": "jenga-hma"}')
    with pytest.raises(ValueError, match="not a tower belief"):
        LayerPatterns.load(tmp_path / "x.json")


@dataclass
class TruthRig:
    """A rig whose blocks come out when ``loose`` says so and are stuck otherwise."""

    spec: TowerSpec
    loose: set[BlockId]
    pushed: list[BlockId] = field(default_factory=list)
    time: float = 0.0

    def push(
        self, block: BlockId, policy: PushPolicy, *, extract_displacement: float, tap: PushTap | None
    ) -> PushRecord:
        self.pushed.append(block)
        if block in self.loose:
            return push(block, PushEnd.EXTRACTABLE, extract_displacement)
        return push(block, PushEnd.FORCE_LIMIT, 0.0003)

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        return ExtractionRecord(block.layer, int(block.position), ExtractionEnd.PLACED, slot, 0.0, 0.0)

    def settle(self) -> None:
        return None

    def check(self) -> Termination | None:
        return None


def test_the_belief_chooser_pushes_loose_blocks_first_and_passes_on_stuck_ones() -> None:
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(3), 400, 0.02), LAYERS)
    spec = TowerSpec.sample(4)
    rng = np.random.default_rng(5)
    loose = set()
    for layer in range(LAYERS - 3):  # the toy's patterns, drawn per layer
        flags = PATTERNS[MIDDLE_LOOSE if rng.random() < 0.6 else SIDES_LOOSE]
        loose |= {BlockId(layer, Position(p)) for p in range(3) if flags[p]}
    config = BeliefChoiceConfig(min_loose=0.5)
    rig = TruthRig(spec, loose)
    chooser = BeliefChoice(model, spec, config)
    loop = GameLoop(rig, PolicyController(ConstantPush()), 4, PlayConfig(), chooser=chooser)
    assert loop.play() == Termination.ALL_EXPLORED
    game = loop.record(None, 0.0, 0.0)
    assert game.score == len(loose), "every loose block is found"
    stuck_pushes = sum(b not in loose for b in rig.pushed)
    assert stuck_pushes <= LAYERS - 3, "at most one stuck push a layer: it tells the rest"
    assert set(game.skipped) == set(spec.playable_blocks()) - set(rig.pushed)
    assert len(game.tower_beliefs) == len(game.pushes) + 1
    # random choice on the same rig pushes every block
    rig2 = TruthRig(spec, loose)
    GameLoop(rig2, PolicyController(ConstantPush()), 4, PlayConfig(), chooser=RandomChoice()).play()
    assert len(rig2.pushed) == 3 * (LAYERS - 3)


def test_the_chooser_keeps_a_layers_last_support() -> None:
    spec = TowerSpec.sample(0)
    chooser = BeliefChoice(LayerPatterns.uniform(), spec)
    left, middle, right = (BlockId(0, p) for p in Position)
    chooser.belief.remove(left, ExtractionRecord(0, 0, ExtractionEnd.PLACED, (18, 0), 0.0, 0.0))
    assert chooser.belief.unsupported(middle) and not chooser.belief.unsupported(right)
    rng = np.random.default_rng(0)
    assert chooser.choose([middle], rng) is None, "pulling the middle leaves the right block alone"
    assert chooser.choose([middle, right], rng) == 1


def test_belief_calibration_scores_the_blocks_not_pushed_yet() -> None:
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(3), 400, 0.02), LAYERS)
    spec = TowerSpec.sample(4)
    loose = {BlockId(layer, Position.MIDDLE) for layer in range(LAYERS - 3)}
    rig = TruthRig(spec, loose)
    loop = GameLoop(
        rig, PolicyController(ConstantPush()), 4, PlayConfig(max_pushes=10), chooser=BeliefChoice(model, spec)
    )
    loop.play()
    truth = np.full(3 * LAYERS, np.nan)
    truth[: 3 * (LAYERS - 3)] = 0.0
    truth[[b.index for b in loose]] = 1.0
    game = replace(loop.record(None, 0.0, 0.0), movable=truth)
    scored = {c["after"]: c for c in belief_calibration([game])}
    assert set(scored) == {0, 5, 10}
    assert scored[0]["blocks"] == 3 * (LAYERS - 3) and scored[10]["blocks"] == 3 * (LAYERS - 3) - 10
    assert sum(b["blocks"] for b in scored[5]["calibration"]) == scored[5]["blocks"]
    assert 0.0 <= scored[10]["brier"] < scored[0]["brier"], "pushes teach the belief"
    felt = scored[10]["felt"]
    assert felt is not None and 0 < felt["blocks"] < scored[10]["blocks"]
    assert felt["brier"] < felt["brier_constant"], "in a felt layer the belief beats the loose fraction"


def test_pushes_that_balance_the_tower_on_one_line_are_fragile_and_weighed_down() -> None:
    spec = TowerSpec.sample(0)
    model = LayerPatterns.uniform()
    chooser = BeliefChoice(model, spec, BeliefChoiceConfig(fragile_weight=1.0))
    left, middle, right = (BlockId(4, p) for p in Position)
    above = BlockId(5, Position.LEFT)
    placed = ExtractionRecord(4, 0, ExtractionEnd.PLACED, (18, 0), 0.0, 0.0)
    assert not chooser.belief.fragile(right) and not chooser.belief.fragile(above)
    chooser.belief.remove(left, placed)
    assert chooser.belief.fragile(right), "the layer would be left on its middle"
    assert not chooser.belief.fragile(middle) and chooser.belief.unsupported(middle)
    chooser.belief.remove(right, replace(placed, position=2))
    assert chooser.belief.fragile(above), "layer 5 rests on layer 4's middle alone"
    rng = np.random.default_rng(0)
    other = BlockId(7, Position.LEFT)
    assert chooser.choose([above, other], rng) == 1, "the same P(loose), the fragile push waits"
    assert chooser.choose([above], rng) == 0, "and is pushed when nothing else is left"
    with pytest.raises(ValueError, match="fragile_weight"):
        BeliefChoiceConfig(fragile_weight=-1.0)


def test_the_fall_risk_of_a_push_is_learnt_per_load_band_and_orders_the_choice() -> None:
    top, low = BlockId(LAYERS - 4, Position.LEFT), BlockId(2, Position.LEFT)
    fell = [push(top, PushEnd.FORCE_LIMIT), push(low, PushEnd.FORCE_LIMIT), push(top, PushEnd.EXTRACTABLE, 0.03)]
    risks = push_risks(fell, [], LAYERS, "tower_toppled")
    assert risks == [(3, False), (15, False), (3, True)], "the tower fell on its last push"
    assert not any(f for _, f in push_risks(fell, [], LAYERS, "all_explored"))
    # towers that fall on pushes of their top layers, never below
    risks = [(3, k % 5 == 0) for k in range(100)] + [(15, False)] * 100
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(3), 200, 0.0), LAYERS, risks=risks)
    assert model.risk_at(3) > 0.1 and 0 < model.risk_at(15) < 0.02, "shrunk towards the pooled rate"
    back = LayerPatterns.from_dict(model.to_dict())
    np.testing.assert_array_equal(back.risk, model.risk)
    # the same P(loose) (the uniform patterns), the safer band first; without the risk, either
    flat = replace(LayerPatterns.uniform(), risk=model.risk)
    spec = TowerSpec.sample(0)
    rng = np.random.default_rng(0)
    assert {BeliefChoice(flat, spec).choose([top, low], rng) for _ in range(5)} == {1}
    plain = BeliefChoice(flat, spec, BeliefChoiceConfig(weigh_risk=False))
    assert {plain.choose([top, low], rng) for _ in range(20)} == {0, 1}


def test_belief_tracking_plays_the_random_game_and_keeps_the_belief() -> None:
    model = LayerPatterns.fit(toy_layers(np.random.default_rng(3), 400, 0.02), LAYERS)
    spec = TowerSpec.sample(4)
    loose = {BlockId(layer, Position.MIDDLE) for layer in range(LAYERS - 3)}
    played = []
    for chooser in (RandomChoice(), BeliefTracking(model, spec)):
        rig = TruthRig(spec, loose)
        loop = GameLoop(rig, PolicyController(ConstantPush()), 4, PlayConfig(max_pushes=12), chooser=chooser)
        loop.play()
        played.append((rig.pushed, loop.record(None, 0.0, 0.0)))
    (random_order, random_game), (tracked_order, tracked_game) = played
    assert tracked_order == random_order, "the same draws, the same game"
    assert not random_game.tower_beliefs and len(tracked_game.tower_beliefs) == 12 + 1
