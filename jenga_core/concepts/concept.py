"""The four concepts (abstractions) of a pushed block's behaviour, as the paper names them.

A concept is a latent property of the physics, not a label given to the simulation: the
clustering (:mod:`jenga_core.concepts.clustering`) finds clusters in push samples and names
each one from its mean force and displacement (:mod:`jenga_core.concepts.naming`). Models and
inference refer to concepts by these codes, in this order (one-hot index).
"""

from __future__ import annotations

import enum


class Concept(enum.IntEnum):
    """A pushed block's behaviour over a sample; the value is its one-hot index."""

    NO_BLOCK = 0
    """The finger is not touching a block: negligible force, no motion (start of a push)."""
    NO_MOVE = 1
    """The block resists and stays: force climbs, little or no translation (stuck)."""
    EASY_MOVE = 2
    """The block moves with little resistance."""
    HARD_MOVE = 3
    """The block moves, but against a meaningful resistance."""

    @property
    def label(self) -> str:
        """The name a person reads: ``"no block"``, ``"no move"``, ...."""
        return self.name.lower().replace("_", " ")


N_CONCEPTS = len(Concept)
