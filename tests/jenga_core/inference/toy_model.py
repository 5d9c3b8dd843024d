"""A fixed toy dynamics model with four clearly different concept dynamics, and synthetic pushes.

Per 1 mm step of the finger (J_x += 1 mm in every concept):

- NO_BLOCK: the block stays, the force stays at 0 N;
- NO_MOVE (stuck): the block stays, the force climbs 0.6 N;
- EASY_MOVE: the block moves 1 mm, the force settles at 0.1 N;
- HARD_MOVE: the block moves 0.5 mm, the force settles at 0.7 N.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Self

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.inference.belief import PushBuffer
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import STATE_DIM, STATE_FIELDS

QX = STATE_FIELDS.index("q_x")
FX = STATE_FIELDS.index("f_x")
JX = STATE_FIELDS.index("J_x")
QZ = STATE_FIELDS.index("q_z")

STEP = 0.001
"""Finger travel per sample, metres."""
MOTION = {Concept.NO_BLOCK: 0.0, Concept.NO_MOVE: 0.0, Concept.EASY_MOVE: 0.001, Concept.HARD_MOVE: 0.0005}
"""Block displacement per sample, metres."""
FORCE_CLIMB = 0.6
"""Force rise per sample of a stuck block, newtons."""
FORCE_LEVEL = {Concept.NO_BLOCK: 0.0, Concept.EASY_MOVE: 0.1, Concept.HARD_MOVE: 0.7}
"""Force a concept settles at, newtons."""
STD = np.array([0.0002, 0.0002, 0.0002, 0.005, 0.03, 0.03, 0.0001, 0.0001, 0.0001])
"""Predictive standard deviation of each state component (SI units)."""


class ToyConceptModel:
    """A hand-written concept-conditioned model (nothing to fit)."""

    uses_concepts = True

    def fit(self, data: TransitionSet) -> None:
        raise NotImplementedError("the toy model is fixed")

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        if concepts is None:
            raise ValueError("the toy model needs concepts")
        states = np.asarray(states, dtype=float).reshape(-1, STATE_DIM)
        concepts = np.asarray(concepts)
        mean = states.copy()
        mean[:, JX] += STEP
        for concept in Concept:
            rows = concepts == concept
            mean[rows, QX] += MOTION[concept]
            if concept == Concept.NO_MOVE:
                mean[rows, FX] += FORCE_CLIMB
            else:
                mean[rows, FX] = FORCE_LEVEL[concept]
        return StatePrediction(mean, np.broadcast_to(STD, mean.shape).copy())

    def sample(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        concepts: np.ndarray | None,
        rng: np.random.Generator,
        n_samples: int = 1,
    ) -> np.ndarray:
        pred = self.predict(states, actions, concepts)
        return pred.sample(rng, n_samples)

    def save(self, path: Path) -> None:
        raise NotImplementedError("the toy model is fixed")

    @classmethod
    def load(cls, path: Path) -> Self:
        raise NotImplementedError("the toy model is fixed")


def start_state() -> np.ndarray:
    """The first state of a push: finger 4 mm before the face of a block 21 mm above the table."""
    s = np.zeros(STATE_DIM)
    s[QZ] = 0.0215
    s[JX] = -0.004
    return s


def simulate_push(
    concepts: Sequence[Concept], obs_std: np.ndarray, rng: np.random.Generator
) -> tuple[PushBuffer, TransitionSet]:
    """A push whose true concept at each step is ``concepts[t]``: the true states follow the toy
    model's predictive distribution, the buffer holds them with observation noise ``obs_std``."""
    model = ToyConceptModel()
    action = np.array([0.0, 0.0, 0.0])
    true = [start_state()]
    for c in concepts:
        true.append(model.sample(true[-1][None, :], action[None, :], np.array([int(c)]), rng)[0, 0])
    observed = np.array(true) + obs_std * rng.standard_normal((len(true), STATE_DIM))
    buffer = PushBuffer(observed[0])
    for y in observed[1:]:
        buffer.append(action, y)
    n = len(concepts)
    data = TransitionSet.from_arrays(
        np.array(true[:-1]), np.zeros((n, 3)), np.array(true[1:]), concepts=np.array([int(c) for c in concepts])
    )
    return buffer, data
