from __future__ import annotations

import numpy as np

from jenga_core.game.play import (
    GameRecord,
    NoGameListener,
    PlayConfig,
    PolicyController,
    Table1,
    consecutive_score,
    play_game,
    table1_counts,
)
from jenga_core.game.records import TowerRun
from jenga_core.game.termination import Termination
from jenga_core.primitives.push import ConstantPush
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.sim.blocks import Position, TowerSpec


def _push(position: Position, end: PushEnd) -> PushRecord:
    return PushRecord(4, int(position), end, (), 0.0, 0.0, 0.0)


def _extraction(position: Position, end: ExtractionEnd, slot: tuple[int, int] | None = (18, 0)) -> ExtractionRecord:
    return ExtractionRecord(4, int(position), end, slot, 0.0, 0.0)


def _consistent(table: Table1) -> None:
    for group in (table.all, table.side, table.middle):
        assert group.push_successes <= group.push_tries
        assert group.extract_tries <= group.push_successes, "only an extractable block is extracted"
        assert group.extract_successes <= group.extract_tries
        assert group.place_tries == group.extract_successes
        assert group.place_successes <= group.place_tries
    for name in ("push_tries", "push_successes", "extract_tries", "extract_successes", "place_successes"):
        assert getattr(table.all, name) == getattr(table.side, name) + getattr(table.middle, name)


def test_table1_counts_follow_the_papers_success_definitions() -> None:
    pushes = (
        _push(Position.LEFT, PushEnd.EXTRACTABLE),
        _push(Position.LEFT, PushEnd.FORCE_LIMIT),
        _push(Position.MIDDLE, PushEnd.EXTRACTABLE),
        _push(Position.RIGHT, PushEnd.EXTRACTABLE),
        _push(Position.RIGHT, PushEnd.RETRACT),
        _push(Position.MIDDLE, PushEnd.NO_ACCESS),
        _push(Position.RIGHT, PushEnd.EXTRACTABLE),
    )
    extractions = (
        _extraction(Position.LEFT, ExtractionEnd.PLACED),
        _extraction(Position.MIDDLE, ExtractionEnd.DROPPED, slot=None),  # slipped while pulled
        _extraction(Position.RIGHT, ExtractionEnd.DROPPED),  # pulled clear, fell off the top
        _extraction(Position.RIGHT, ExtractionEnd.TOWER_DISTURBED),
    )
    spec = TowerSpec.sample(0)
    run = TowerRun(spec, pushes, extractions, Termination.ALL_EXPLORED, 0.0, 0.0)
    table = table1_counts([run])
    a = table.all
    assert (a.push_tries, a.push_successes) == (6, 4), "a no-access push is no try"
    assert (a.extract_tries, a.extract_successes) == (4, 2)
    assert (a.place_tries, a.place_successes) == (2, 1)
    assert (table.middle.push_tries, table.middle.push_successes, table.middle.extract_successes) == (1, 1, 0)
    assert (table.side.extract_tries, table.side.place_successes) == (3, 1)
    assert a.rate("push") == 4 / 6
    assert np.isnan(table1_counts([]).all.rate("place"))
    _consistent(table)
    game = GameRecord(0, spec, pushes, extractions, 1, None, Termination.ALL_EXPLORED, (None,) * 7, 0.0, 0.0)
    assert table1_counts([game, run]).all.push_tries == 12, "games and exploration runs count alike"


def test_the_score_counts_placements_until_the_first_failure() -> None:
    placed = _extraction(Position.LEFT, ExtractionEnd.PLACED)
    failed = _extraction(Position.LEFT, ExtractionEnd.TOWER_DISTURBED)
    assert consecutive_score([]) == 0
    assert consecutive_score([placed, placed]) == 2
    assert consecutive_score([placed, failed, placed, placed]) == 1
    assert consecutive_score([failed, placed]) == 0


class _Heard(NoGameListener):
    def __init__(self) -> None:
        self.events: list[str] = []

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
        self.events.append("push")

    def extracted(self, record: ExtractionRecord) -> None:
        self.events.append("extract")

    def game_ended(self, record: GameRecord) -> None:
        self.events.append("end")


def test_a_short_game_on_a_simulated_tower_is_recorded_consistently() -> None:
    heard = _Heard()
    config = PlayConfig(max_pushes=3)
    game = play_game(0, PolicyController(ConstantPush()), config, heard, expected_max=21)
    assert game.termination == Termination.PUSH_BUDGET
    assert len(game.pushes) == 3 and len(game.belief_traces) == 3
    assert game.expected_max == 21 and game.spec == TowerSpec.sample(0)
    blocks = [(p.layer, p.position) for p in game.pushes]
    assert len(set(blocks)) == 3, "every push is on an untried block"
    assert all(layer < game.spec.layers - game.spec.config.untouchable_top_layers for layer, _ in blocks)
    extractable = [p for p in game.pushes if p.end == PushEnd.EXTRACTABLE]
    assert len(game.extractions) == len(extractable) >= 1, "this tower's game extracts a block"
    assert 0 <= game.score <= game.placed <= len(game.extractions)
    assert heard.events.count("push") == 3 and heard.events.count("extract") == len(game.extractions)
    assert heard.events[-1] == "end"
    _consistent(table1_counts([game]))
    again = play_game(0, PolicyController(ConstantPush()), PlayConfig(max_pushes=2))
    assert [(p.layer, p.position, p.end) for p in again.pushes] == [
        (p.layer, p.position, p.end) for p in game.pushes[:2]
    ], "the same seed plays the same game"
    np.testing.assert_array_equal(again.pushes[0].states(), game.pushes[0].states())
