"""Which blocks of a tower move: probing every playable block from the tower's rest state.

A block is *movable* when a straight push at the middle of its end face moves it 15 mm
before the pusher's force limit is reached. Each block is probed from the same settled
tower (the state is restored between probes), so that one probe's damage never decides the
next. This is how ``jenga tower stats`` measures the movable fraction against the paper's 47%.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from jenga_core.game.exploration import MOVABLE_DISPLACEMENT
from jenga_core.primitives.push import ConstantPush, PushConfig, push
from jenga_core.primitives.records import PushEnd, PushRecord
from jenga_core.sim.blocks import BlockId, TowerConfig, TowerSpec
from jenga_core.sim.physics import PhysicsConfig
from jenga_core.sim.tower import TowerSim

LOAD_THRESHOLD = 0.01
"""Blocks carrying less than this (newtons) from the layer above count as unloaded."""
STUCK_DISPLACEMENT = 0.001
"""A push stopped by the force limit that moved its block less than this (metres) is the stuck example."""
EASY_FORCE = 0.5
"""A push that reached its goal with a largest force under this (newtons) is the easy example."""


@dataclass(frozen=True)
class ProbeConfig:
    tower: TowerConfig = field(default_factory=TowerConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    push: PushConfig = field(default_factory=PushConfig)
    settle_time: float = 1.0
    drift_time: float = 10.0
    """Simulated seconds the tower is left alone to measure its drift (0 skips it)."""
    movable_displacement: float = MOVABLE_DISPLACEMENT


@dataclass(frozen=True)
class BlockProbe:
    """One block's probe: did it move 15 mm, how far, at what force, and ground truth
    (the load it carried at rest, newtons; the geometric clearance under the layer above,
    metres) for analysis."""

    block: str
    layer: int
    position: int
    movable: bool
    displacement: float
    max_force: float
    end: str
    samples: int
    load: float
    clearance: float


@dataclass(frozen=True)
class TowerStats:
    seed: int
    movable_fraction: float
    unloaded_fraction: float
    """Fraction of playable blocks carrying (almost) no load at rest (ground truth)."""
    drift: float
    """Largest block displacement (metres) over ``drift_time`` left alone, after settling."""
    drift_time: float
    samples: int
    wall_time: float
    blocks: tuple[BlockProbe, ...]


def measure_drift(sim: TowerSim, duration: float) -> float:
    """Leave the tower alone for ``duration`` seconds; the largest block displacement (m)."""
    start = sim.block_positions()
    sim.step_for(duration)
    return float(np.linalg.norm(sim.block_positions() - start, axis=1).max())


def probe_tower(
    seed: int, config: ProbeConfig | None = None, *, on_block: Callable[[int, int], None] | None = None
) -> TowerStats:
    """Build and settle the tower of ``seed``, measure its drift, and probe every playable block;
    ``on_block(k, n)`` hears each probe start (block ``k``, 0-based, of ``n``)."""
    config = config or ProbeConfig()
    wall0 = time.perf_counter()
    spec = TowerSpec.sample(seed, config.tower)
    sim = TowerSim(spec, config.physics, settle_time=config.settle_time)
    rest = sim.snapshot()
    loads = sim.block_loads()
    clearance = spec.support_clearance()
    drift = measure_drift(sim, config.drift_time) if config.drift_time > 0 else float("nan")
    probes = []
    samples = 0
    playing = spec.playable_blocks()
    for k, block in enumerate(playing):
        if on_block is not None:
            on_block(k, len(playing))
        sim.restore(rest)
        record = push(sim, block, ConstantPush(), config.push, goal_displacement=config.movable_displacement)
        samples += len(record.samples)
        probes.append(
            BlockProbe(
                block=str(block),
                layer=block.layer,
                position=int(block.position),
                movable=record.displacement >= config.movable_displacement,
                displacement=record.displacement,
                max_force=record.max_force,
                end=record.end.value,
                samples=len(record.samples),
                load=float(loads[block.index]),
                clearance=float(clearance[block.layer, int(block.position)]),
            )
        )
    playable = [b.index for b in spec.playable_blocks()]
    return TowerStats(
        seed=seed,
        movable_fraction=float(np.mean([p.movable for p in probes])),
        unloaded_fraction=float(np.mean(loads[playable] < LOAD_THRESHOLD)),
        drift=drift,
        drift_time=config.drift_time,
        samples=samples,
        wall_time=time.perf_counter() - wall0,
        blocks=tuple(probes),
    )


def break_free_force(
    sim: TowerSim, block: BlockId, push_config: PushConfig | None = None, travel: float = 0.002
) -> float:
    """The largest in-plane force (N) a straight push needs to move ``block`` by ``travel``.

    The push runs with a high force limit (default 8 N) so that a stuck block is shoved
    until it breaks free; it damages the tower, so restore a snapshot afterwards.
    """
    cfg = push_config or replace(PushConfig(), force_limit=8.0)
    record = push(sim, block, ConstantPush(), cfg, goal_displacement=travel)
    return record.max_force


def example_pushes(seed: int, config: ProbeConfig | None = None) -> tuple[PushRecord, PushRecord]:
    """A stuck push and an easy one on the settled tower of ``seed``: straight pushes at the
    middle of the face of the playable blocks in order (the tower restored between them) until
    one stops at the force limit without moving and one slides 15 mm (the paper's Fig. 5 cases)."""
    config = config or ProbeConfig()
    spec = TowerSpec.sample(seed, config.tower)
    sim = TowerSim(spec, config.physics, settle_time=config.settle_time)
    rest = sim.snapshot()
    stuck: PushRecord | None = None
    easy: PushRecord | None = None
    for block in spec.playable_blocks():
        sim.restore(rest)
        record = push(sim, block, ConstantPush(), config.push, goal_displacement=config.movable_displacement)
        if stuck is None and record.end == PushEnd.FORCE_LIMIT and record.displacement < STUCK_DISPLACEMENT:
            stuck = record
        elif easy is None and record.end == PushEnd.GOAL and record.max_force < EASY_FORCE:
            easy = record
        if stuck is not None and easy is not None:
            return stuck, easy
    raise ValueError(f"tower {seed} has no stuck or no easy block")
