"""``jenga bench sim``: push samples per second of the exploration loop, on one core."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from jenga_core.game.exploration import ExplorationConfig, explore_tower, tower_seeds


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
    )
