"""The one game loop: settling after every primitive, a refused grasp as a failed push, and the
oracle's look-ahead on a rewindable rig."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jenga_core.game.oracle import OracleController
from jenga_core.game.play import GameLoop, PlayConfig, PolicyController, Turn, consecutive_score, sim_rig
from jenga_core.game.termination import Termination
from jenga_core.primitives.push import ConstantPush, PushPolicy, PushTap
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.tower import TowerSim
from tests.conftest import SettledTower


@dataclass
class ScriptedRig:
    """A rig whose every push comes out; the gripper refuses the blocks in ``refuse``."""

    spec: TowerSpec
    refuse: set[BlockId]
    log: list[str] = field(default_factory=list)
    time: float = 0.0

    def push(
        self, block: BlockId, policy: PushPolicy, *, extract_displacement: float, tap: PushTap | None
    ) -> PushRecord:
        self.log.append(f"push {block}")
        return PushRecord(block.layer, int(block.position), PushEnd.EXTRACTABLE, (), extract_displacement, 0.2, 0.0)

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        self.log.append(f"extract {block}")
        end = ExtractionEnd.NOT_EXTRACTABLE if block in self.refuse else ExtractionEnd.PLACED
        return ExtractionRecord(block.layer, int(block.position), end, None if block in self.refuse else slot, 0.0, 0.0)

    def settle(self) -> None:
        self.log.append("settle")

    def check(self) -> Termination | None:
        return None


def test_a_refused_grasp_is_a_failed_push_and_the_streak_goes_on() -> None:
    spec = TowerSpec.sample(0)
    first = GameLoop(ScriptedRig(spec, set()), PolicyController(ConstantPush()), 0, PlayConfig(max_pushes=5))
    first.play()
    order = [BlockId(p.layer, Position(p.position)) for p in first.pushes]
    rig = ScriptedRig(spec, {order[1]})
    loop = GameLoop(rig, PolicyController(ConstantPush()), 0, PlayConfig(max_pushes=5))
    assert loop.play() == Termination.PUSH_BUDGET
    game = loop.record(None, 0.0, 0.0)
    assert [p.end for p in game.pushes] == [PushEnd.EXTRACTABLE, PushEnd.UNGRASPABLE] + [PushEnd.EXTRACTABLE] * 3
    assert len(game.extractions) == 4 and game.score == 4, "the refusal neither counts nor ends the streak"
    # the tower is left to settle after every primitive, before the next one
    assert rig.log[:5] == [f"push {order[0]}", "settle", f"extract {order[0]}", "settle", f"push {order[1]}"]
    assert rig.log[5:8] == ["settle", f"extract {order[1]}", f"push {order[2]}"]
    refused = ExtractionRecord(4, 0, ExtractionEnd.NOT_EXTRACTABLE, None, 0.0, float("nan"))
    placed = ExtractionRecord(4, 1, ExtractionEnd.PLACED, (18, 0), 0.0, 0.0)
    assert consecutive_score([placed, refused, placed]) == 2


class Refuser(OracleController):
    """An oracle that keeps nothing: every turn is tried and undone."""

    def accept(self, turn: Turn) -> bool:
        super().accept(turn)
        return False


def test_a_turn_the_oracle_does_not_keep_is_undone(tower: SettledTower) -> None:
    sim = tower.fresh()
    start = sim.block_positions()
    oracle = Refuser()
    loop = GameLoop(sim_rig(sim, PlayConfig()), oracle, 0, PlayConfig())
    for _ in range(3):
        assert loop.turn() is None
    assert oracle.tried == 3 and len(loop.skipped) == 3 and not loop.pushes and not loop.extractions
    np.testing.assert_allclose(sim.block_positions(), start, atol=1e-9)
    assert loop.layout.occupied == {}


def test_the_oracle_keeps_only_turns_that_end_with_the_block_placed_and_the_tower_standing() -> None:
    oracle = OracleController()
    heard: list[str] = []

    class Listener:
        def game_started(self, spec: TowerSpec) -> None:
            heard.append("start")

        def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
            heard.append(record.end.value)

        def extracted(self, record: ExtractionRecord) -> None:
            heard.append(record.end.value)

        def game_ended(self, record: object) -> None:
            heard.append("end")

        def believed(self, loose: np.ndarray) -> None:
            heard.append("belief")

    config = PlayConfig(max_pushes=4)
    sim = TowerSim(TowerSpec.sample(1000))
    loop = GameLoop(sim_rig(sim, config), oracle, 1000, config, Listener())
    loop.play()
    game = loop.record(None, sim.time, 0.0)
    assert game.score == len(game.pushes) == game.placed == 4
    assert all(p.end == PushEnd.EXTRACTABLE for p in game.pushes)
    assert oracle.kept == 4 and oracle.tried == 4 + len(game.skipped) and game.skipped
    assert heard == ["start"] + ["extractable", "placed"] * 4, "the listener hears only the turns kept"
