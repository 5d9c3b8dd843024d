"""Experiments under a monitor: progress, towers and push steps reported, and a stop request
that closes the run as cancelled with only whole pushes recorded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jenga_core.experiments.explore import Exploration, ExploreRequest
from jenga_core.experiments.monitor import QuietMonitor, StepInfo
from jenga_core.experiments.play import Games, PlayRequest
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM
from jenga_core.sim.tower import TowerSim
from jenga_core.store import schema as db
from jenga_core.store.cancelled import RunCancelled
from jenga_core.store.store import TrialStore


class Recording(QuietMonitor):
    """Keeps what it is told; asks to stop after ``stop_after`` push steps."""

    def __init__(self, stop_after: int | None = None) -> None:
        self.stop_after = stop_after
        self.opened_with: tuple[int, int, str] | None = None
        self.advances: list[int] = []
        self.sims: list[TowerSim] = []
        self.steps: list[StepInfo] = []
        self.phases: list[tuple[str, float]] = []

    def opened(self, run_id: int, total: int, unit: str) -> None:
        self.opened_with = (run_id, total, unit)

    def advanced(self, n: int = 1) -> None:
        self.advances.append(n)

    def phase(self, text: str, fraction: float = 0.0) -> None:
        self.phases.append((text, fraction))

    def watch(self, sim: TowerSim) -> None:
        self.sims.append(sim)

    def stepped(self, info: StepInfo) -> None:
        self.steps.append(info)

    def stop_requested(self) -> bool:
        return self.stop_after is not None and len(self.steps) >= self.stop_after


@pytest.fixture
def store(tmp_path: Path) -> TrialStore:
    return TrialStore.open(f"sqlite:///{tmp_path / 'jenga.db'}")


def test_an_exploration_reports_progress_towers_and_steps(store: TrialStore) -> None:
    exploration = Exploration(store, ExploreRequest(towers=1, seed=3, max_pushes=2))
    run_id = exploration.open()
    monitor = Recording()
    runs = exploration.run(monitor)
    assert monitor.opened_with == (run_id, 1, "tower")
    assert monitor.advances == [1]
    assert len(monitor.sims) == 1 and monitor.sims[0].spec.seed == runs[0].spec.seed
    samples = sum(len(p.samples) for p in runs[0].pushes)
    assert samples <= len(monitor.steps) <= samples + len(runs[0].pushes)
    assert {s.push for s in monitor.steps} == {0, 1}
    assert monitor.phases == [("tower 1 of 1, push 1", 0.0), ("tower 1 of 1, push 2", 0.5)], "one phase a push"
    first = monitor.steps[0]
    assert first.state.shape == (STATE_DIM,) and first.action.shape == (ACTION_DIM,) and first.belief is None
    assert store.get_run(run_id).status == db.RunStatus.FINISHED
    assert store.count_samples(run_id) == samples


def test_games_say_each_probe_and_push_as_a_phase(store: TrialStore) -> None:
    games = Games(store, PlayRequest(model_dir=None, player="exploration", towers=2, max_pushes=2))
    games.open()
    monitor = Recording()
    games.run(monitor)
    words = [text for text, _ in monitor.phases]
    probes = [w for w in words if "probing" in w]
    assert probes[0] == "tower 1 of 2, probing block 1 of 45" and probes[-1] == "tower 2 of 2, probing block 45 of 45"
    assert [w for w in words if "push" in w] == [f"tower {t} of 2, push {p}" for t in (1, 2) for p in (1, 2)]
    assert [f for text, f in monitor.phases if "push 2" in text] == [0.5, 0.5], "half the push budget done"


def test_a_stop_request_cancels_the_run_and_keeps_whole_pushes(store: TrialStore) -> None:
    exploration = Exploration(store, ExploreRequest(towers=2, seed=4))
    run_id = exploration.open()
    monitor = Recording(stop_after=60)
    with pytest.raises(RunCancelled):
        exploration.run(monitor)
    info = store.get_run(run_id)
    assert info.status == db.RunStatus.CANCELLED and info.error == "cancelled on request"
    arrays = store.run_samples(run_id)
    push_ids, per_push = np.unique(arrays.push_id, return_counts=True)
    seen = sorted({s.push for s in monitor.steps})
    # every push before the one the stop fell in is recorded whole; that one is recorded
    # only if the stop came after its last step
    assert len(push_ids) in (len(seen) - 1, len(seen))
    for ordinal, count in enumerate(per_push):
        streamed = sum(1 for s in monitor.steps if s.push == ordinal)
        assert count <= streamed <= count + 1


def test_an_exploration_refuses_bad_requests() -> None:
    for kwargs in ({"towers": 0}, {"seed": -1}, {"max_pushes": 0}, {"workers": 0}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            ExploreRequest(**kwargs)  # type: ignore[arg-type]
