"""What an experiment tells whoever runs it, and how it is asked to stop."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from jenga_core.sim.tower import TowerSim
from jenga_core.store.cancelled import RunCancelled

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class StepInfo:
    """One push step as the robot saw it before acting.

    ``push`` the push's ordinal within the run; ``step`` the step within the push;
    ``block`` the pushed block's index (layer-major); ``state`` (9,) the state vector
    (``records.STATE_FIELDS``, push frame, SI units); ``action`` (3,) the action chosen
    (``records.ACTION_FIELDS``); ``belief`` (n_concepts,) the controller's current belief
    over concepts, or None where nothing infers (exploration).
    """

    push: int
    step: int
    block: int
    state: np.ndarray
    action: np.ndarray
    belief: np.ndarray | None


class Monitor(Protocol):
    """Told how an experiment goes; asked whether to stop."""

    def opened(self, run_id: int, total: int, unit: str) -> None:
        """The run is open; ``total`` units of work (towers, games, phases) lie ahead."""

    def advanced(self, n: int = 1) -> None:
        """``n`` more units are done."""

    def phase(self, text: str, fraction: float = 0.0) -> None:
        """What the experiment does now, in words ("tower 2 of 5, push 14"); ``fraction`` (0 to 1)
        of the current unit done, which refines the estimate of the time left."""

    def watch(self, sim: TowerSim) -> None:
        """A new tower is being played on ``sim`` (called from the worker that steps it)."""

    def stepped(self, info: StepInfo) -> None:
        """A push step (called from the worker that steps the sim)."""

    def believed(self, loose: np.ndarray) -> None:
        """A game's belief over its tower, when it chooses its blocks by one: P(loose) by block
        index (3 * layers,), NaN where none; before the first push and after every turn (called
        from the worker that plays it; the array is the game's own: copy what is kept)."""

    def stop_requested(self) -> bool:
        """True once the experiment should stop (it raises :class:`RunCancelled`)."""


class QuietMonitor:
    """A :class:`Monitor` that hears nothing and never stops the run; subclass it."""

    def opened(self, run_id: int, total: int, unit: str) -> None:
        return None

    def advanced(self, n: int = 1) -> None:
        return None

    def phase(self, text: str, fraction: float = 0.0) -> None:
        return None

    def watch(self, sim: TowerSim) -> None:
        return None

    def stepped(self, info: StepInfo) -> None:
        return None

    def believed(self, loose: np.ndarray) -> None:
        return None

    def stop_requested(self) -> bool:
        return False


class PushCounter:
    """Pushes recorded so far in a run, over all its towers (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.value = 0

    def add(self) -> None:
        with self._lock:
            self.value += 1


class PushPhases:
    """Tells a monitor the phase of each tower's pushes: ``tower k of n, push p`` as each push
    starts (one call a push, not a step), with the fraction of the tower's push budget done."""

    def __init__(self, monitor: Monitor, towers: Sequence[int], max_pushes: int | None) -> None:
        self.monitor = monitor
        self._index = {seed: k for k, seed in enumerate(towers)}
        self._n = len(towers)
        self._limit = max_pushes
        self._lock = threading.Lock()
        self._pushes: dict[int, int] = {}

    def probing(self, tower_seed: int, block: int, blocks: int) -> None:
        """Block ``block`` (0-based) of ``blocks`` is probed for the tower's expected maximum."""
        head = self._head(tower_seed)
        self.monitor.phase(f"{head}probing block {block + 1} of {blocks}", 0.0)

    def step(self, tower_seed: int, step: int) -> None:
        """A push step on the tower of ``tower_seed``; step 0 starts a push."""
        if step != 0:
            return
        with self._lock:
            push = self._pushes[tower_seed] = self._pushes.get(tower_seed, 0) + 1
        fraction = 0.0 if self._limit is None else min(1.0, (push - 1) / self._limit)
        self.monitor.phase(f"{self._head(tower_seed)}push {push}", fraction)

    def _head(self, tower_seed: int) -> str:
        k = self._index.get(tower_seed)
        return "" if k is None else f"tower {k + 1} of {self._n}, "


def check_stop(monitor: Monitor) -> None:
    """Raise :class:`RunCancelled` if ``monitor`` asks the experiment to stop."""
    if monitor.stop_requested():
        raise RunCancelled("cancelled on request")


def run_in_order(fn: Callable[[T], R], items: Sequence[T], workers: int, monitor: Monitor) -> list[R]:
    """``[fn(x) for x in items]`` on ``workers`` threads (MuJoCo releases the GIL while it
    steps), results in order; the monitor advances by one as each finishes, in order."""
    if workers <= 1:
        out: list[R] = []
        for item in items:
            check_stop(monitor)
            out.append(fn(item))
            monitor.advanced(1)
        return out
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(fn, item) for item in items]
        results = []
        try:
            for fut in futures:
                results.append(fut.result())
                monitor.advanced(1)
        finally:
            for fut in futures:
                fut.cancel()
        return results
