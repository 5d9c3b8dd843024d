"""The paper's base exploration policy and nominal execution loop (Task Specifications).

Select an untried playable block at random; push it with randomized contact locations and
headings; if it comes out beyond the extract trigger, extract it and place it on top; go on
until every playable block has been tried, a block has dropped, or the tower has toppled.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from jenga_core.game.records import TowerRun
from jenga_core.game.termination import Termination, TerminationConfig, check
from jenga_core.primitives.extract import ExtractConfig, TopLayout, extract_place
from jenga_core.primitives.push import PushConfig, PushObservation, PushTap, push
from jenga_core.primitives.records import ExtractionRecord, PushEnd, PushRecord
from jenga_core.sim.blocks import BlockId, TowerConfig, TowerSpec
from jenga_core.sim.physics import PhysicsConfig
from jenga_core.sim.streams import TowerStream, tower_rng
from jenga_core.sim.tower import TowerSim

MOVABLE_DISPLACEMENT = 0.015
"""A block is movable when a push moves it this far (metres) before the force limit."""


@dataclass
class RandomPushPolicy:
    """The base exploration policy's push: a random contact location, then a random walk of
    contact location and random headings at every step. It never retracts by choice; the
    push primitive's force limit does that.

    ``heading_sd`` (radians) and ``lateral_sd`` (metres) are the spread of each step's
    heading and change of contact location; ``lateral_range`` bounds the first contact
    location (metres either side of the face's centre).
    """

    rng: np.random.Generator
    heading_sd: float = 0.08
    lateral_sd: float = 0.0008
    lateral_range: float = 0.006
    _w: float = 0.0

    def start(self, block: BlockId) -> float:
        self._w = float(self.rng.uniform(-self.lateral_range, self.lateral_range))
        return self._w

    def act(self, obs: PushObservation) -> np.ndarray:
        if obs.step > 0:
            self._w = float(
                np.clip(self._w + self.rng.normal(0.0, self.lateral_sd), -self.lateral_range, self.lateral_range)
            )
        phi = float(self.rng.normal(0.0, self.heading_sd))
        return np.array([phi, self._w, 0.0])


@dataclass(frozen=True)
class ExplorationConfig:
    """Everything that decides an exploration run, besides its seed."""

    tower: TowerConfig = field(default_factory=TowerConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    push: PushConfig = field(default_factory=PushConfig)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    heading_sd: float = 0.08
    lateral_sd: float = 0.0008
    settle_time: float = 1.0
    max_pushes: int | None = None
    """Stop a tower after this many pushes (a budget for quick runs; None: no budget)."""


class ExplorationListener(Protocol):
    """Told what happens as a tower is explored (a recorder, a progress bar, a viewer)."""

    def tower_started(self, spec: TowerSpec) -> None: ...

    def pushed(self, record: PushRecord) -> None: ...

    def extracted(self, record: ExtractionRecord) -> None: ...

    def tower_ended(self, run: TowerRun) -> None: ...


class NoListener:
    """An :class:`ExplorationListener` that does nothing; subclass it to hear some events."""

    def tower_started(self, spec: TowerSpec) -> None:
        return None

    def pushed(self, record: PushRecord) -> None:
        return None

    def extracted(self, record: ExtractionRecord) -> None:
        return None

    def tower_ended(self, run: TowerRun) -> None:
        return None


def tower_seeds(seed: int, towers: int) -> list[int]:
    """Seeds of a run's towers, drawn from the run's seed (one tower per seed)."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(towers)]


def explore_tower(
    tower_seed: int,
    config: ExplorationConfig,
    listener: ExplorationListener | None = None,
    *,
    watch: Callable[[TowerSim], None] | None = None,
    tap: PushTap | None = None,
) -> TowerRun:
    """Run the nominal execution loop on a new tower built from ``tower_seed``.

    ``listener`` hears of the tower, each push and extraction as they happen, and the end.
    ``watch`` is handed the tower's sim once it is built (a live viewer follows it), ``tap``
    each push step (see :func:`~jenga_core.primitives.push.push`). The same seed and config
    give the same run, sample for sample.
    """
    events: ExplorationListener = listener or NoListener()
    wall0 = time.perf_counter()
    spec = TowerSpec.sample(tower_seed, config.tower)
    sim = TowerSim(spec, config.physics, settle_time=config.settle_time)
    if watch is not None:
        watch(sim)
    events.tower_started(spec)
    rng = tower_rng(tower_seed, TowerStream.EXPLORATION)
    policy = RandomPushPolicy(rng, heading_sd=config.heading_sd, lateral_sd=config.lateral_sd)
    layout = TopLayout(first_layer=spec.layers)
    untried = spec.playable_blocks()
    pushes: list[PushRecord] = []
    extractions: list[ExtractionRecord] = []
    termination: Termination | None = None
    while untried and termination is None:
        if config.max_pushes is not None and len(pushes) >= config.max_pushes:
            termination = Termination.PUSH_BUDGET
            break
        block = untried.pop(int(rng.integers(len(untried))))
        record = push(
            sim, block, policy, config.push, extract_displacement=config.extract.trigger_displacement, tap=tap
        )
        pushes.append(record)
        events.pushed(record)
        termination = check(sim, config.termination)
        if termination is None and record.end == PushEnd.EXTRACTABLE:
            extraction = extract_place(sim, block, layout, rng, config.extract)
            extractions.append(extraction)
            events.extracted(extraction)
            termination = check(sim, config.termination)
    run = TowerRun(
        spec=spec,
        pushes=tuple(pushes),
        extractions=tuple(extractions),
        termination=termination or Termination.ALL_EXPLORED,
        sim_time=sim.time,
        wall_time=time.perf_counter() - wall0,
    )
    events.tower_ended(run)
    return run
