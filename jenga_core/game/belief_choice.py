"""The tower belief's block chooser: push the blocks most likely loose first, for the risk they
carry; weigh what a push teaches about its layer, keep a layer's last support, and stop when
nothing left is likely loose.

The score is a streak: a block placed counts, a fallen tower ends the game. Pushing blocks in
the order that maximises the expected streak, sum_k p_k prod_{j<=k} (1 - r_j) for blocks loose
with p and a fall risk r per push, sorts them by p (1 - r) / r (swap two neighbours to see it).
Every turn therefore scores each untried block by its P(loose) under the game's
:class:`~jenga_core.game.tower_belief.TowerBelief` (plus ``info_weight`` times what its push would
teach about the other blocks of its layer, :meth:`TowerBelief.information`), and, with
``weigh_risk``, by that index with the risk the belief's model learnt for the block's load band
(:meth:`TowerBelief.risk`). A block whose extraction would leave its layer holding the layer
above on one outer block (:meth:`TowerBelief.unsupported`) is never pushed: the layer above
would tip over its edge. When no other untried block's P(loose) reaches ``min_loose``, the
chooser passes and the game ends: a stuck block pushed scores nothing and loads the tower up to
the force limit. Ties go to the game's generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from jenga_core.game.tower_belief import LayerPatterns, TowerBelief
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushRecord
from jenga_core.sim.blocks import BlockId, TowerSpec

TIE = 1e-9
"""Scores within this of the best are drawn among at random."""


@dataclass(frozen=True)
class BeliefChoiceConfig:
    """How :class:`BeliefChoice` weighs the blocks: ``info_weight`` (per nat) on what a push
    teaches about its layer's other blocks; ``min_loose``, the P(loose) below which a block is
    not worth a push (0: every block is pushed in the end); ``fragile_weight``, below."""

    info_weight: float = 0.0
    min_loose: float = 0.0
    fragile_weight: float = 0.0
    """What a push that balances the tower on one line (:meth:`TowerBelief.fragile`) costs in
    P(loose): 1 pushes such blocks only when no other is left."""
    weigh_risk: bool = True
    """Order by P(loose) (1 - risk) / risk (the model's fall risk of a push) rather than by
    P(loose) alone; a model without risks orders by P(loose)."""

    def __post_init__(self) -> None:
        if self.info_weight < 0:
            raise ValueError(f"info_weight must be at least 0, got {self.info_weight}")
        if self.fragile_weight < 0:
            raise ValueError(f"fragile_weight must be at least 0, got {self.fragile_weight}")
        if not 0.0 <= self.min_loose <= 1.0:
            raise ValueError(f"min_loose must be 0 to 1, got {self.min_loose}")


@dataclass
class BeliefChoice:
    """A :class:`~jenga_core.game.choice.BlockChooser` over a :class:`TowerBelief` of ``spec``
    under ``model`` (see the module docstring)."""

    model: LayerPatterns
    spec: TowerSpec
    config: BeliefChoiceConfig = field(default_factory=BeliefChoiceConfig)

    def __post_init__(self) -> None:
        self.belief = TowerBelief(self.model, self.spec)

    def scores(self, untried: Sequence[BlockId], loose: np.ndarray | None = None) -> np.ndarray:
        """Each untried block's score (len(untried),): P(loose) plus the weighted information,
        less the fragile weight, as the risk index when risks are weighed. ``loose``: the
        belief's :meth:`TowerBelief.loose` when the caller has it already."""
        loose = self.belief.loose() if loose is None else loose
        score = np.array([loose[b.index] for b in untried])
        if self.config.info_weight > 0:
            score += self.config.info_weight * np.array([self.belief.information(b) for b in untried])
        if self.config.fragile_weight > 0:
            score -= self.config.fragile_weight * np.array([self.belief.fragile(b) for b in untried], dtype=float)
        if self.config.weigh_risk:
            risk = np.array([self.belief.risk(b) for b in untried])
            if (risk > 0).all():
                score = np.clip(score, 0.0, None) * (1.0 - risk) / risk
        return score

    def choose(self, untried: Sequence[BlockId], rng: np.random.Generator) -> int | None:
        loose = self.belief.loose()
        worth = np.array([loose[b.index] >= self.config.min_loose for b in untried])
        if not worth.any():
            return None
        allowed = worth & np.array([not self.belief.unsupported(b) for b in untried])
        if not allowed.any():
            return None
        score = np.where(allowed, self.scores(untried, loose), -np.inf)
        best = np.flatnonzero(score >= score.max() - TIE)
        return int(best[int(rng.integers(len(best)))])

    def observe(self, block: BlockId, push: PushRecord, extraction: ExtractionRecord | None) -> None:
        self.belief.observe(block, push)
        if extraction is not None and extraction.end != ExtractionEnd.NOT_EXTRACTABLE:
            self.belief.remove(block, extraction)

    def loose(self) -> np.ndarray | None:
        return self.belief.loose()


@dataclass
class BeliefTracking(BeliefChoice):
    """The paper's random choice (the same draws as :class:`~jenga_core.game.choice.RandomChoice`,
    so the same games) that keeps the tower belief as it goes: how well the belief predicts the
    pushes of the paper's random-order games is measured on them."""

    def choose(self, untried: Sequence[BlockId], rng: np.random.Generator) -> int | None:
        return int(rng.integers(len(untried)))
