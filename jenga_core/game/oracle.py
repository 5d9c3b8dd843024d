"""The reference ceiling: a player with perfect knowledge of the simulated tower.

The paper measures a game against the tower's *static* expected maximum: the movable blocks of
the tower as built. A game cannot always reach it: blocks change as the game goes (a block
loose at the start is stuck under the blocks laid on top; pulling a loaded block drags the top
section). :class:`OracleController` plays the same game as any controller (the game's random
order, the same push and extract/place primitives, the same settling and termination checks),
but before each action it plays the whole turn (push, settle, extract/place, settle) from a
snapshot of the tower (:class:`~jenga_core.game.play.Foresight` on a
:class:`~jenga_core.game.rig.Rewindable` rig) and keeps it only if the block ends placed and the
tower stands; otherwise the tower is brought back and the block skipped. It reads the
simulation's truth (the outcome of the turn itself): it exists for simulated towers only, and is
labelled ``oracle`` wherever it shows. Its score is the ceiling HMA is measured against, beside
the static maximum.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jenga_core.game.play import Turn
from jenga_core.primitives.push import ConstantPush, PushPolicy
from jenga_core.primitives.records import ExtractionEnd, PushRecord
from jenga_core.sim.blocks import BlockId

ORACLE = "oracle"
"""The name the oracle goes by in commands, runs and figures."""


@dataclass
class OracleController:
    """A :class:`~jenga_core.game.play.GameController` and
    :class:`~jenga_core.game.play.Foresight` with perfect knowledge: it pushes every block with
    ``policy`` (straight at the face's middle) and keeps a turn only when the block was placed and
    no termination holds. :attr:`tried` and :attr:`kept` count the turns it saw and kept."""

    policy: PushPolicy = field(default_factory=ConstantPush)
    tried: int = 0
    kept: int = 0

    def begin_push(self, block: BlockId) -> PushPolicy:
        return self.policy

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        return None

    def accept(self, turn: Turn) -> bool:
        self.tried += 1
        ok = turn.termination is None and turn.extraction is not None and turn.extraction.end == ExtractionEnd.PLACED
        self.kept += ok
        return ok
