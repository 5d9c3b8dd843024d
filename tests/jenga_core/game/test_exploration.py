from __future__ import annotations

import gzip
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jenga_core.game.exploration import ExplorationConfig, RandomPushPolicy, explore_tower, tower_seeds
from jenga_core.game.records import load_runs, save_runs, summarize
from jenga_core.game.termination import Termination
from jenga_core.primitives.extract import ExtractConfig
from jenga_core.primitives.push import PushObservation
from jenga_core.primitives.records import ExtractionEnd, PushEnd
from jenga_core.sim.blocks import BlockId, Position


def test_random_push_policy_stays_on_the_face() -> None:
    policy = RandomPushPolicy(np.random.default_rng(0))
    block = BlockId(0, Position.LEFT)
    starts = [policy.start(block) for _ in range(50)]
    assert max(np.abs(starts)) <= policy.lateral_range
    actions = np.array([policy.act(PushObservation(block, k, np.zeros(9), 0.0, 0.0)) for k in range(200)])
    assert np.all(np.abs(actions[:, 1]) <= policy.lateral_range)
    assert actions[:, 1].std() > 0.0005, "contact location is randomized"
    assert 0.05 < actions[:, 0].std() < 0.12, "headings are randomized"
    assert np.all(actions[:, 2] == 0.0)


def test_exploration_is_deterministic_and_round_trips_through_a_file(tmp_path: Path) -> None:
    config = replace(ExplorationConfig(), max_pushes=4)
    seed = tower_seeds(7, 1)[0]
    a = explore_tower(seed, config)
    b = explore_tower(seed, config)
    assert a.termination == Termination.PUSH_BUDGET
    assert len(a.pushes) == 4
    for pa, pb in zip(a.pushes, b.pushes, strict=True):
        assert (pa.layer, pa.position, pa.end) == (pb.layer, pb.position, pb.end)
        np.testing.assert_array_equal(pa.states(), pb.states())
        np.testing.assert_array_equal(pa.actions(), pb.actions())
    path = tmp_path / "run.json.gz"
    save_runs(path, [a], meta={"seed": 7})
    (loaded,), meta = load_runs(path)
    assert meta == {"seed": 7}
    assert loaded.spec == a.spec
    assert loaded.termination == a.termination
    for pa, pl in zip(a.pushes, loaded.pushes, strict=True):
        np.testing.assert_array_equal(pa.next_states(), pl.next_states())
        assert pa.end == pl.end and pa.displacement == pl.displacement
    assert loaded.extractions == a.extractions


def test_a_bad_run_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "bad.json.gz"
    with gzip.open(path, "wt") as fh:
        fh.write('{"format": 99, "meta": {}, "towers": []}')
    with pytest.raises(ValueError, match="unknown run file format"):
        load_runs(path)


@pytest.mark.slow
def test_a_whole_tower_is_explored_until_a_termination_holds() -> None:
    run = explore_tower(tower_seeds(0, 1)[0], ExplorationConfig())
    summary = summarize([run])
    assert run.termination in (Termination.ALL_EXPLORED, Termination.BLOCK_DROPPED, Termination.TOWER_TOPPLED)
    if run.termination == Termination.ALL_EXPLORED:
        assert len(run.pushes) == 45
    tried = {(p.layer, p.position) for p in run.pushes}
    assert len(tried) == len(run.pushes), "each block is tried once"
    assert all(layer < 15 for layer, _ in tried)
    # Every push that brought its block out is followed by an extract/place, unless the
    # run ended on that very push.
    extractable = sum(p.end == PushEnd.EXTRACTABLE for p in run.pushes)
    assert extractable - 1 <= summary.extractions_tried <= extractable
    for record in run.extractions:
        if record.end == ExtractionEnd.PLACED:
            assert record.slot is not None and record.slot[0] >= 18
            assert record.placement_error < ExtractConfig().max_placement_error
    assert summary.samples == sum(len(p.samples) for p in run.pushes)
    assert summary.push_ends.get(PushEnd.EXTRACTABLE.value, 0) == extractable
