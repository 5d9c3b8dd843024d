"""The simulated rig: a game's primitives and the tower's watch on a MuJoCo tower, stepped directly.

:class:`SimRig` is the :class:`~jenga_core.game.rig.GameRig` of a sim session: the push primitive
(:func:`~jenga_core.primitives.push.push`), extract/place
(:func:`~jenga_core.primitives.extract.extract_place`), settling
(:func:`~jenga_core.sim.settle.settle`, with sleeping islands) and the paper's termination
criteria, all on the simulation's ground truth. It is :class:`~jenga_core.game.rig.Rewindable`: a
snapshot of the simulation and the top layout brings the whole rig back.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from jenga_core.game.termination import Termination, TerminationConfig, check
from jenga_core.primitives.extract import ExtractConfig, TopLayout, extract_place
from jenga_core.primitives.push import PushConfig, PushPolicy, PushTap, push
from jenga_core.primitives.records import ExtractionRecord, PushRecord
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.settle import SettleConfig, Settled, settle
from jenga_core.sim.tower import Snapshot, TowerSim


@dataclass(frozen=True)
class _Mark:
    snapshot: Snapshot
    occupied: dict[tuple[int, int], int]
    settles: int


class SimRig:
    """A :class:`~jenga_core.game.rig.GameRig` on ``sim``: pushes with ``push``, extracts with
    ``extract`` (into the slot the game draws), settles with ``settle`` (None: no settling between
    actions) and checks ``termination``. :attr:`settles` keeps how each settle went."""

    def __init__(
        self,
        sim: TowerSim,
        push: PushConfig,
        extract: ExtractConfig,
        termination: TerminationConfig,
        settle: SettleConfig | None,
    ) -> None:
        self.sim = sim
        self.push_config = push
        self.extract_config = extract
        self.termination = termination
        self.settle_config = settle
        self.layout = TopLayout(first_layer=sim.spec.layers)
        self.settles: list[Settled] = []
        self._rng = np.random.default_rng(0)  # unused: the game hands extract/place its slot

    @property
    def spec(self) -> TowerSpec:
        return self.sim.spec

    @property
    def time(self) -> float:
        return self.sim.time

    def push(
        self, block: BlockId, policy: PushPolicy, *, extract_displacement: float, tap: PushTap | None
    ) -> PushRecord:
        return push(
            self.sim,
            block,
            policy,
            self.push_config,
            extract_displacement=extract_displacement,
            min_protrusion=self.extract_config.min_protrusion + self.extract_config.handover_margin,
            tap=tap,
        )

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        return extract_place(self.sim, block, self.layout, self._rng, self.extract_config, slot=slot)

    def settle(self) -> None:
        if self.settle_config is not None:
            self.settles.append(settle(self.sim, self.settle_config))

    def check(self) -> Termination | None:
        return check(self.sim, self.termination)

    def mark(self) -> object:
        return _Mark(self.sim.snapshot(), copy.deepcopy(self.layout.occupied), len(self.settles))

    def rewind(self, mark: object) -> None:
        if not isinstance(mark, _Mark):
            raise TypeError(f"not a mark of a SimRig: {mark!r}")
        self.sim.restore(mark.snapshot)
        self.layout.occupied = copy.deepcopy(mark.occupied)
        del self.settles[mark.settles :]
