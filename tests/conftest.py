"""Shared fixtures: one settled tower per session, restored before each use."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# Labs under test start on an empty trial database: the shipped learning curve is imported only
# where a test asks for it (tests/server/test_shipped_curve.py).
os.environ.setdefault("JENGA_SHIPPED_CURVE", os.devnull)

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.tower import Snapshot, TowerSim

TOWER_SEED = 0


@dataclass
class SettledTower:
    sim: TowerSim
    rest: Snapshot
    loads: np.ndarray

    def fresh(self) -> TowerSim:
        self.sim.restore(self.rest)
        return self.sim

    def loose_block(self, max_layer: int = 5) -> BlockId:
        """A low block carrying no load: the layer above rests on its neighbours."""
        for block in self.sim.spec.playable_blocks():
            if block.layer <= max_layer and self.loads[block.index] < 0.001:
                return block
        raise LookupError("no loose low block in this tower")

    def stuck_blocks(self, layers: range, min_load: float = 1.0) -> list[BlockId]:
        return [b for b in self.sim.spec.playable_blocks() if b.layer in layers and self.loads[b.index] > min_load]


@pytest.fixture(scope="session")
def settled_tower() -> SettledTower:
    sim = TowerSim(TowerSpec.sample(TOWER_SEED))
    return SettledTower(sim=sim, rest=sim.snapshot(), loads=sim.block_loads())


@pytest.fixture
def tower(settled_tower: SettledTower) -> Iterator[SettledTower]:
    settled_tower.fresh()
    yield settled_tower
    settled_tower.fresh()
