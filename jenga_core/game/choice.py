"""Which block a game pushes next: the :class:`BlockChooser` protocol and the paper's choice.

The game unit (:class:`~jenga_core.game.play.GameLoop`) asks its chooser for the next block among
the untried playable ones, and tells it what every turn showed. The paper's chooser,
:class:`RandomChoice`, draws uniformly from the game's generator. A chooser that keeps a belief
over the tower (:class:`~jenga_core.game.belief_choice.BeliefChoice`) answers :meth:`loose` with
it, so that a game records and shows it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, Protocol

import numpy as np

from jenga_core.primitives.records import ExtractionRecord, PushRecord
from jenga_core.sim.blocks import BlockId

Choice = Literal["random", "belief"]
"""How a game chooses its blocks: the paper's uniform draw, or the tower belief's chooser."""
CHOICES: tuple[Choice, ...] = ("random", "belief")


class BlockChooser(Protocol):
    """What picks a game's next block and hears how each turn went."""

    def choose(self, untried: Sequence[BlockId], rng: np.random.Generator) -> int | None:
        """The index into ``untried`` (non-empty) of the block to push next; None passes: the
        game skips every untried block and ends (nothing left is worth a push)."""
        ...

    def observe(self, block: BlockId, push: PushRecord, extraction: ExtractionRecord | None) -> None:
        """Told one turn: the block pushed, its push record and its extraction (None when the push
        did not hand over, or the gripper refused it)."""
        ...

    def loose(self) -> np.ndarray | None:
        """The belief over the tower: P(loose) of each block (shape (3 * layers,), by
        :attr:`~jenga_core.sim.blocks.BlockId.index`; NaN where nothing is believed, such as the
        untouchable top), or None when the chooser keeps no belief."""
        ...


class RandomChoice:
    """The paper's choice: an untried playable block uniformly at random, from the game's
    generator (one integer draw a turn, so a game replays as before). It keeps no belief."""

    def choose(self, untried: Sequence[BlockId], rng: np.random.Generator) -> int | None:
        return int(rng.integers(len(untried)))

    def observe(self, block: BlockId, push: PushRecord, extraction: ExtractionRecord | None) -> None:
        return None

    def loose(self) -> np.ndarray | None:
        return None
