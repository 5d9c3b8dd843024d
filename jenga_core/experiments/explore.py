"""An exploration run: the nominal execution loop on new random towers, recorded push by push."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from jenga_core.experiments.monitor import (
    Monitor,
    PushCounter,
    PushPhases,
    QuietMonitor,
    StepInfo,
    check_stop,
    run_in_order,
)
from jenga_core.game.exploration import ExplorationConfig, explore_tower, tower_seeds
from jenga_core.game.records import TowerRun
from jenga_core.primitives.push import PushObservation
from jenga_core.primitives.records import PushRecord
from jenga_core.store.recording import StoreRecorder
from jenga_core.store.schema import RunKind, SessionKind
from jenga_core.store.store import TrialStore

MAX_TOWERS = 1000
"""Most towers one exploration or one run of games takes (a guard), a count."""
MAX_SEED = 2**32 - 1
"""Largest seed of a run's towers (an unsigned 32-bit integer)."""


@dataclass(frozen=True)
class ExploreRequest:
    """``towers`` new towers from ``seed`` (one tower seed each, drawn from it); ``max_pushes``
    per tower (None: every playable block); ``workers`` threads (towers side by side)."""

    towers: int = 1
    seed: int = 0
    max_pushes: int | None = None
    workers: int = 1
    config: ExplorationConfig = field(default_factory=ExplorationConfig)

    def __post_init__(self) -> None:
        if not 1 <= self.towers <= MAX_TOWERS:
            raise ValueError(f"towers must be 1 to {MAX_TOWERS}, got {self.towers}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be 0 to {MAX_SEED}, got {self.seed}")
        if self.max_pushes is not None and self.max_pushes < 1:
            raise ValueError(f"max_pushes must be at least 1, got {self.max_pushes}")
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")

    @property
    def exploration(self) -> ExplorationConfig:
        return replace(self.config, max_pushes=self.max_pushes)

    @property
    def tower_seeds(self) -> list[int]:
        return tower_seeds(self.seed, self.towers)

    def params(self) -> dict[str, Any]:
        return {
            "command": "explore",
            "towers": self.towers,
            "tower_seeds": self.tower_seeds,
            "config": asdict(self.exploration),
        }


class _Recorder(StoreRecorder):
    """Records each push and tells the monitor; stops the run between pushes on request."""

    def __init__(self, store: TrialStore, run_id: int, monitor: Monitor, counter: PushCounter) -> None:
        super().__init__(store, run_id)
        self.monitor = monitor
        self.counter = counter

    def pushed(self, record: PushRecord) -> None:
        super().pushed(record)
        self.counter.add()
        check_stop(self.monitor)


class Exploration:
    """Open with :meth:`open` (the run id is known at once), then :meth:`run` it."""

    kind = RunKind.EXPLORATION
    unit = "tower"

    def __init__(self, store: TrialStore, request: ExploreRequest) -> None:
        self.store = store
        self.request = request
        self.run_id: int | None = None

    def open(self, code_version: str = "unknown", session: SessionKind = SessionKind.SIM) -> int:
        self.run_id = self.store.open_run(
            RunKind.EXPLORATION,
            self.request.params(),
            seed=self.request.seed,
            code_version=code_version,
            session=session,
        )
        return self.run_id

    def run(self, monitor: Monitor | None = None) -> list[TowerRun]:
        """Explore every tower (raises :class:`RunCancelled` if the monitor asks to stop; the
        run then closes as cancelled with every finished push recorded)."""
        if self.run_id is None:
            raise RuntimeError("open the exploration before running it")
        mon = monitor or QuietMonitor()
        run_id = self.run_id
        config = self.request.exploration
        mon.opened(run_id, self.request.towers, self.unit)
        counter = PushCounter()
        phases = PushPhases(mon, self.request.tower_seeds, config.max_pushes)

        def one(tower_seed: int) -> TowerRun:
            recorder = _Recorder(self.store, run_id, mon, counter)

            def tap(obs: PushObservation, action: np.ndarray) -> None:
                check_stop(mon)
                phases.step(tower_seed, obs.step)
                mon.stepped(StepInfo(counter.value, obs.step, obs.block.index, obs.state, action, None))

            return explore_tower(tower_seed, config, recorder, watch=mon.watch, tap=tap)

        with self.store.closing(run_id):
            check_stop(mon)
            return run_in_order(one, self.request.tower_seeds, self.request.workers, mon)
