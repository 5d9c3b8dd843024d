"""Recording explorations and games into the store as they happen: one transaction per push
(and one for a push's beliefs, one for each belief over the tower)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from jenga_core.game.records import TowerRun
from jenga_core.primitives.records import ExtractionRecord, PushRecord
from jenga_core.sim.blocks import TowerSpec
from jenga_core.store.store import TrialStore

if TYPE_CHECKING:
    from jenga_core.game.play import GameRecord


class StoreRecorder:
    """An exploration listener that writes each tower, push (with its samples) and
    extraction of one run to a :class:`TrialStore` the moment it happens."""

    def __init__(self, store: TrialStore, run_id: int) -> None:
        self.store = store
        self.run_id = run_id
        self.tower_id: int | None = None
        self._ordinal = 0
        self.last_push: int | None = None

    @property
    def pushes(self) -> int:
        """Pushes recorded so far on the current tower."""
        return self._ordinal

    def current_tower(self) -> int:
        if self.tower_id is None:
            raise RuntimeError("a push was recorded before its tower")
        return self.tower_id

    def tower_started(self, spec: TowerSpec) -> None:
        self.tower_id = self.store.add_tower(self.run_id, spec)
        self._ordinal = 0
        self.last_push = None

    def pushed(self, record: PushRecord) -> None:
        self.last_push = self.store.append_push(self.run_id, self.current_tower(), self._ordinal, record)
        self._ordinal += 1

    def extracted(self, record: ExtractionRecord) -> None:
        self.store.append_extraction(self.run_id, self.current_tower(), self.last_push, record)

    def tower_ended(self, run: TowerRun) -> None:
        self.store.set_tower_termination(self.current_tower(), run.termination.value)


class GameRecorder:
    """A game listener that writes each game's tower, pushes (with samples), the belief over
    concepts after every sample, extractions, the belief over the tower before the first push and
    after each one (when the game chooses by one) and the game's score to a :class:`TrialStore`."""

    def __init__(self, store: TrialStore, run_id: int, concept_names: tuple[str, ...]) -> None:
        self._towers = StoreRecorder(store, run_id)
        self.store = store
        self.run_id = run_id
        self.concept_names = concept_names

    def game_started(self, spec: TowerSpec) -> None:
        self._towers.tower_started(spec)

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
        self._towers.pushed(record)
        push_id = self._towers.last_push
        if beliefs is None or push_id is None or not len(record.samples):
            return
        # beliefs[t] is the belief after t transitions: sample i's is beliefs[i + 1].
        after = np.asarray(beliefs)[1 : len(record.samples) + 1]
        self.store.add_beliefs(self.run_id, self.concept_names, after, self.store.sample_ids(push_id)[: len(after)])

    def extracted(self, record: ExtractionRecord) -> None:
        self._towers.extracted(record)

    def believed(self, loose: np.ndarray) -> None:
        """The belief over the tower, kept with the game's tower and its pushes so far."""
        self.store.add_tower_belief(self.run_id, self._towers.current_tower(), self._towers.pushes, loose)

    def game_ended(self, record: GameRecord) -> None:
        tower_id = self._towers.current_tower()
        self.store.set_tower_termination(tower_id, record.termination.value)
        self.store.add_game(self.run_id, tower_id, record.score, record.termination.value)
