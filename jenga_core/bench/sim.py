"""``jenga bench sim``: push samples per second of the exploration loop, on one core, and what
sleeping islands save where the tower rests (a game's settling between actions)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

from jenga_core.game.exploration import ExplorationConfig, explore_tower, tower_seeds
from jenga_core.game.play import GameLoop, PlayConfig, PolicyController, sim_rig
from jenga_core.primitives.push import ConstantPush
from jenga_core.sim.blocks import TowerSpec
from jenga_core.sim.physics import PhysicsConfig
from jenga_core.sim.tower import TowerSim


@dataclass(frozen=True)
class RestBench:
    """Where the tower rests, with sleeping islands (``asleep``) and without (``awake``).

    ``*_rest_steps_per_second``: physics steps a second of the settled tower left to rest for
    ``rest_time`` simulated seconds; ``*_settle_wall``: wall seconds a game of ``game_pushes``
    straight pushes spent settling the tower after its primitives (``settles`` of them,
    :func:`~jenga_core.sim.settle.settle`), ``*_settle_waited`` the simulated seconds they waited;
    ``speedup``: the rest's steps a second asleep over awake; ``settle_speedup``: the game's
    settling wall time awake over asleep.
    """

    rest_time: float
    game_pushes: int
    settles: int
    asleep_rest_steps_per_second: float
    awake_rest_steps_per_second: float
    asleep_settle_wall: float
    awake_settle_wall: float
    asleep_settle_waited: float
    awake_settle_waited: float
    speedup: float
    settle_speedup: float


def bench_rest(
    seed: int = 0, physics: PhysicsConfig | None = None, rest_time: float = 1.0, game_pushes: int = 10
) -> RestBench:
    """Time the tower of ``seed`` resting, and a short game's settling, asleep and awake."""
    physics = physics or PhysicsConfig()
    figures: dict[str, tuple[float, float, float, int]] = {}
    spec = TowerSpec.sample(seed)
    for name, sleep in (("asleep", True), ("awake", False)):
        config = PlayConfig(physics=replace(physics, sleep=sleep), max_pushes=game_pushes)
        sim = TowerSim(spec, config.physics)
        wall0 = time.perf_counter()
        with sim.resting():
            sim.step_for(rest_time)
        rest_rate = rest_time / physics.timestep / (time.perf_counter() - wall0)
        sim = TowerSim(spec, config.physics)
        rig = sim_rig(sim, config)
        GameLoop(rig, PolicyController(ConstantPush()), seed, config).play()
        wall = sum(s.wall_time for s in rig.settles)
        waited = sum(s.waited for s in rig.settles)
        figures[name] = (rest_rate, wall, waited, len(rig.settles))
    asleep, awake = figures["asleep"], figures["awake"]
    return RestBench(
        rest_time=rest_time,
        game_pushes=game_pushes,
        settles=asleep[3],
        asleep_rest_steps_per_second=asleep[0],
        awake_rest_steps_per_second=awake[0],
        asleep_settle_wall=asleep[1],
        awake_settle_wall=awake[1],
        asleep_settle_waited=asleep[2],
        awake_settle_waited=awake[2],
        speedup=asleep[0] / awake[0],
        settle_speedup=awake[1] / asleep[1],
    )


@dataclass(frozen=True)
class SimBench:
    """Figures of the exploration loop run on one thread.

    ``samples_per_second``: push samples over the whole loop's wall time (tower build and
    settle, pushes, extract/place, checks). ``push_samples_per_second``: samples over the
    time spent inside pushes only. ``real_time_factor``: simulated seconds per wall second.
    """

    towers: int
    seed: int
    samples: int
    pushes: int
    extractions: int
    wall_time: float
    sim_time: float
    samples_per_second: float
    push_samples_per_second: float
    real_time_factor: float
    steps_per_second: float
    timestep: float
    push_share: float
    extract_share: float
    other_share: float
    terminations: dict[str, int]
    rest: RestBench


def bench_sim(
    towers: int = 2,
    seed: int = 0,
    config: ExplorationConfig | None = None,
    on_tower: Callable[[], None] | None = None,
) -> SimBench:
    config = config or ExplorationConfig()
    wall = sim_time = push_time = extract_time = 0.0
    samples = pushes = extractions = 0
    terms: dict[str, int] = {}
    for tower_seed in tower_seeds(seed, towers):
        t0 = time.perf_counter()
        run = explore_tower(tower_seed, config)
        wall += time.perf_counter() - t0
        sim_time += run.sim_time
        samples += run.n_samples
        pushes += len(run.pushes)
        extractions += len(run.extractions)
        push_time += sum(p.wall_time for p in run.pushes)
        extract_time += sum(e.wall_time for e in run.extractions)
        terms[run.termination.value] = terms.get(run.termination.value, 0) + 1
        if on_tower is not None:
            on_tower()
    return SimBench(
        towers=towers,
        seed=seed,
        samples=samples,
        pushes=pushes,
        extractions=extractions,
        wall_time=wall,
        sim_time=sim_time,
        samples_per_second=samples / wall,
        push_samples_per_second=samples / push_time if push_time > 0 else float("nan"),
        real_time_factor=sim_time / wall,
        steps_per_second=sim_time / config.physics.timestep / wall,
        timestep=config.physics.timestep,
        push_share=push_time / wall,
        extract_share=extract_time / wall,
        other_share=max(0.0, 1.0 - (push_time + extract_time) / wall),
        terminations=terms,
        rest=bench_rest(seed, config.physics),
    )
