"""The random streams drawn from one tower's seed: each consumer of randomness in an
exploration or a game has its own generator, ``SeedSequence([tower_seed, stream])``, so that
what one draws never shifts what another draws, and a tower's seed replays its whole game."""

from __future__ import annotations

import enum

import numpy as np


class TowerStream(enum.IntEnum):
    """Which stream of a tower's seed a generator draws."""

    EXPLORATION = 1
    """The exploration policy's pushes (heading and contact noise) while exploring a tower."""
    GAME = 2
    """A game's block choice and the slots blocks are placed in on top."""
    EXPLORATION_PLAYER = 3
    """The exploration policy playing a game (the model-free player)."""


def tower_rng(tower_seed: int, stream: TowerStream) -> np.random.Generator:
    """The generator of ``stream`` for the tower of ``tower_seed``."""
    return np.random.default_rng(np.random.SeedSequence([tower_seed, int(stream)]))
