"""Recording an exploration into the store as it happens: one transaction per push."""

from __future__ import annotations

from jenga_core.game.records import TowerRun
from jenga_core.primitives.records import ExtractionRecord, PushRecord
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store.store import TrialStore


class StoreRecorder:
    """An exploration listener that writes each tower, push (with its samples) and
    extraction of one run to a :class:`TrialStore` the moment it happens."""

    def __init__(self, store: TrialStore, run_id: int) -> None:
        self.store = store
        self.run_id = run_id
        self.tower_id: int | None = None
        self._ordinal = 0
        self._last_push: int | None = None

    def _tower(self) -> int:
        if self.tower_id is None:
            raise RuntimeError("a push was recorded before its tower")
        return self.tower_id

    def tower_started(self, spec: TowerSpec) -> None:
        self.tower_id = self.store.add_tower(self.run_id, spec)
        self._ordinal = 0
        self._last_push = None

    def pushed(self, record: PushRecord) -> None:
        self._last_push = self.store.append_push(self.run_id, self._tower(), self._ordinal, record)
        self._ordinal += 1

    def extracted(self, record: ExtractionRecord) -> None:
        self.store.append_extraction(self.run_id, self._tower(), self._last_push, record)

    def tower_ended(self, run: TowerRun) -> None:
        self.store.set_tower_termination(self._tower(), run.termination.value)
