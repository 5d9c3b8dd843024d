"""What a game series records beside each game's pushes: the run's push ordinals, the perceived
state's error per push, and a thread-safe count of the samples streamed."""

from __future__ import annotations

import threading

import numpy as np

from jenga_core.experiments.monitor import Monitor, PushCounter, check_stop
from jenga_core.experiments.observation import PERCEPTION_KEYS
from jenga_core.primitives.records import STATE_DIM, PushRecord
from jenga_core.robot.perceived import PerceivedState
from jenga_core.store.recording import GameRecorder
from jenga_core.store.schema import StepKind
from jenga_core.store.store import TrialStore


class SampleCounter:
    """A thread-safe counter: :meth:`take` returns the value and adds one."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._value = 0

    def take(self) -> int:
        with self._lock:
            value = self._value
            self._value += 1
            return value


class GamesRecorder(GameRecorder):
    """A game series' recorder: each push into the store, its ordinal within the run, the
    perceived-state error of each push (PERCEPTION_KEYS) when an observer sees, a stop check;
    each belief over the tower into the store and on to the monitor (the live view)."""

    def __init__(
        self,
        store: TrialStore,
        run_id: int,
        names: tuple[str, ...],
        monitor: Monitor,
        counter: PushCounter,
        *,
        observer: PerceivedState | None = None,
    ) -> None:
        super().__init__(store, run_id, names)
        self.monitor = monitor
        self.counter = counter
        self.observer = observer
        self.ordinals: list[int] = []
        """The run's ordinal of each push of this game, in order."""
        self._seen = 0

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
        super().pushed(record, beliefs)
        self.ordinals.append(self.counter.value)
        if self.observer is not None:
            self._log_perception(self.counter.value)
        self.counter.add()
        check_stop(self.monitor)

    def believed(self, loose: np.ndarray) -> None:
        super().believed(loose)
        self.monitor.believed(loose)

    def _log_perception(self, push: int) -> None:
        """The RMS error of the push's perceived states against the truth (PERCEPTION_KEYS)."""
        assert self.observer is not None
        seen = self.observer.samples[self._seen :]
        self._seen = len(self.observer.samples)
        if not seen:
            return
        errors = np.array([s.estimate - s.truth for s in seen]).reshape(-1, STATE_DIM)
        rms = np.sqrt(np.mean(errors * errors, axis=0))
        for key, value in zip(PERCEPTION_KEYS, rms, strict=True):
            self.store.log_metric(self.run_id, key, float(value), push, StepKind.PUSH)
