"""Naming a cluster by what it means: from its mean motion and force, never from its order.

A cluster's mean gives the block's motion over a sample (``dq_x``, metres) and the force the
finger applies (``|f|``, newtons). The finger advances 1 mm a sample, so a block that moves
follows it by a good part of that; a block that does not move leaves the finger pressing on it:

- ``|f|`` under ``contact_force`` and little motion: **no block** (the finger touches nothing);
- little motion under force: **no move**;
- motion with a force under ``hard_force``: **easy move**; with more: **hard move**.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.concepts.features import feature_index


@dataclass(frozen=True)
class NamingConfig:
    """Thresholds on a cluster's mean, SI units."""

    contact_force: float = 0.05
    """Below this force (N) the finger is not pushing anything."""
    moving_motion: float = 0.00025
    """A block moves when it follows the finger by this much (m) over a 1 mm sample."""
    hard_force: float = 0.35
    """A moving block resists 'hard' above this force (N): between the 0.1 to 0.15 N a free
    block needs (sliding friction under its own weight, 0.4 x 0.19 N, plus the finger's
    drag) and the force limit of 1.2 N."""


def name_cluster(mean: np.ndarray, config: NamingConfig | None = None) -> Concept:
    """The concept of a cluster from its mean feature vector (17,), SI units."""
    c = config or NamingConfig()
    motion = float(mean[feature_index("dq_x")])
    force = float(np.hypot(mean[feature_index("f_x")], mean[feature_index("f_y")]))
    if motion < c.moving_motion:
        return Concept.NO_BLOCK if force < c.contact_force else Concept.NO_MOVE
    return Concept.EASY_MOVE if force < c.hard_force else Concept.HARD_MOVE
