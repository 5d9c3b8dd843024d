"""Synthetic pushes with known behaviour, for testing the concept learning."""

from __future__ import annotations

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.primitives.records import STATE_FIELDS

_I = {name: k for k, name in enumerate(STATE_FIELDS)}


def synthetic_pushes(
    n_pushes: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """States, actions, next states, push ids and true concepts of ``n_pushes`` pushes.

    Every push starts with 4 samples out of contact (no block), then is a stuck block (force
    climbs 0.6 N a sample, no motion), a free block (follows the finger 1 mm a sample with
    0.12 N) or a hard block (0.6 mm a sample against 0.6 N), one third each.
    """
    states, actions, nexts, push, truth = [], [], [], [], []
    for p in range(n_pushes):
        kind = (Concept.NO_MOVE, Concept.EASY_MOVE, Concept.HARD_MOVE)[p % 3]
        s = np.zeros(len(STATE_FIELDS))
        s[_I["q_z"]] = rng.uniform(0.01, 0.2)
        s[_I["J_x"]] = -0.042
        plan = [Concept.NO_BLOCK] * 4 + [kind] * {Concept.NO_MOVE: 2, Concept.EASY_MOVE: 30, Concept.HARD_MOVE: 15}[
            kind
        ]
        force = 0.0
        for c in plan:
            nxt = s.copy()
            nxt[_I["J_x"]] += 0.001
            if c == Concept.NO_BLOCK:
                force = abs(rng.normal(0.01, 0.005))
                motion = rng.normal(0.0, 2e-5)
            elif c == Concept.NO_MOVE:
                force = force + 0.6 + rng.normal(0.0, 0.05)
                motion = abs(rng.normal(5e-5, 3e-5))
            elif c == Concept.EASY_MOVE:
                force = abs(rng.normal(0.12, 0.04))
                motion = rng.normal(0.001, 0.0001)
            else:
                force = rng.normal(0.6, 0.08)
                motion = rng.normal(0.0006, 0.0001)
            nxt[_I["q_x"]] += motion
            nxt[_I["q_theta"]] += rng.normal(0.0, 0.002)
            nxt[_I["f_x"]] = force
            nxt[_I["f_y"]] = rng.normal(0.0, 0.02) * force
            action = np.array([rng.normal(0.0, 0.08), rng.uniform(-0.006, 0.006), 0.0])
            states.append(s)
            actions.append(action)
            nexts.append(nxt)
            push.append(p)
            truth.append(int(c))
            s = nxt
    return np.array(states), np.array(actions), np.array(nexts), np.array(push), np.array(truth)
