"""A toy dynamics model and a toy inference engine for the controller tests, and their own checks.

The toy model has the four concepts' qualitative physics with known, distinct dynamics (push
frame, SI units, one 1 mm step):

- no block: the finger moves, the force is 0, the block stays;
- no move: the force climbs 0.6 N a step, the block stays;
- easy move: the block moves with the finger (force 0.1 N);
- hard move: it moves 0.7 of the finger's travel against 0.5 N.

A moving block drifts sideways along its yaw (``dq_y = sin(theta) dx``) and turns when pushed
off its centre line (``dtheta = -K (J_y - q_y) dx``): straight pushing lets a small rotation
grow, pushing at the right contact location corrects it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Self

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.inference.belief import Belief, InferenceConfig, PushBuffer
from jenga_core.models.protocol import StatePrediction
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.push import PushObservation, PushPolicy
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.sim.blocks import BlockId, Position

F = {name: i for i, name in enumerate(STATE_FIELDS)}
STEP = 0.001
TURN = 4000.0
"""K: rad of turn per metre of travel per metre of contact offset."""
STD = np.array([1e-4, 1e-4, 1e-4, 2e-3, 0.03, 0.03, 1e-5, 1e-4, 1e-4])


class ToyModel:
    """A hand-written concept-conditioned DynamicsModel (fit does nothing; nothing to save)."""

    uses_concepts = True

    def fit(self, data: TransitionSet) -> None:
        return None

    def predict(self, states: np.ndarray, actions: np.ndarray, concepts: np.ndarray | None = None) -> StatePrediction:
        if concepts is None:
            raise ValueError("the toy model needs concepts")
        s = np.asarray(states, dtype=float)
        phi, w = actions[:, 0], actions[:, 1]
        c = np.asarray(concepts)
        out = s.copy()
        out[:, F["J_x"]] += STEP * np.cos(phi)
        out[:, F["J_y"]] += np.clip(w + STEP * np.sin(phi) - s[:, F["J_y"]], -STEP, STEP)
        follow = np.select([c == Concept.EASY_MOVE, c == Concept.HARD_MOVE], [1.0, 0.7], 0.0)
        dx = follow * STEP * np.cos(phi)
        theta = s[:, F["q_theta"]]
        out[:, F["q_x"]] += dx
        out[:, F["q_y"]] += np.sin(theta) * dx + 0.3 * follow * STEP * np.sin(phi)
        out[:, F["q_theta"]] -= TURN * (s[:, F["J_y"]] - s[:, F["q_y"]]) * dx
        out[:, F["f_x"]] = np.select(
            [c == Concept.NO_MOVE, c == Concept.EASY_MOVE, c == Concept.HARD_MOVE],
            [s[:, F["f_x"]] + 0.6, np.full(len(c), 0.1), np.full(len(c), 0.5)],
            0.0,
        )
        out[:, F["f_y"]] = 0.0
        out[:, F["p"]] += np.select([c == Concept.NO_MOVE, c == Concept.HARD_MOVE], [2e-5, 5e-5], 1e-6)
        return StatePrediction(out, np.broadcast_to(STD, out.shape).copy())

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
        raise NotImplementedError("the toy model has nothing to save")

    @classmethod
    def load(cls, path: Path) -> Self:
        raise NotImplementedError("the toy model has nothing to load")


class ToyInference:
    """A sticky hidden-Markov filter over the concept with the model's Gaussian likelihood
    (the concept stays with probability ``stay`` per step), run over the whole buffer."""

    def __init__(self, model: ToyModel, config: InferenceConfig | None = None, stay: float = 0.8) -> None:
        self.model = model
        self.config = config or InferenceConfig()
        self.stay = stay

    def posterior(self, buffer: PushBuffer) -> Belief:
        std = self.config.observation_std()
        b = np.full(N_CONCEPTS, 1.0 / N_CONCEPTS)
        if len(buffer):
            states, actions, nexts = buffer.window(len(buffer))
            k, n = N_CONCEPTS, len(states)
            pred = self.model.predict(np.tile(states, (k, 1)), np.tile(actions, (k, 1)), np.repeat(np.arange(k), n))
            ll = pred.log_likelihood(np.tile(nexts, (k, 1)), std**2).reshape(k, n)
            move = (1.0 - self.stay) / (k - 1)
            trans = np.full((k, k), move) + np.eye(k) * (self.stay - move)
            for t in range(n):
                logb = np.log(trans @ b) + ll[:, t]
                b = np.exp(logb - logb.max())
                b /= b.sum()
        return Belief(b, buffer.last_state.copy(), std)


def contact_state(theta: float = 0.0, q_y: float = 0.0, gap_steps: int = 0) -> np.ndarray:
    """A push's first state: the block at rest, the finger ``gap_steps`` mm short of its face."""
    s = np.zeros(len(STATE_FIELDS))
    s[F["q_z"]] = 0.05
    s[F["q_theta"]] = theta
    s[F["q_y"]] = q_y
    s[F["J_x"]] = -0.0415 - STEP * gap_steps
    return s


def run_toy_push(
    policy: PushPolicy,
    first: np.ndarray,
    concept: Concept,
    steps: int,
    rng: np.random.Generator,
    *,
    contact_after: int = 0,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Push a toy block with ``policy``: true dynamics are the toy model's draws under "no block"
    for the first ``contact_after`` steps, then ``concept``. Returns the states (T+1, 9), the
    actions (T, 3) and whether the policy retracted."""
    model = ToyModel()
    block = BlockId(5, Position.MIDDLE)
    policy.start(block)
    s = first.copy()
    states: list[np.ndarray] = [s]
    actions: list[np.ndarray] = []
    for step in range(steps):
        obs = PushObservation(block, step, s, STEP * step, float(s[F["q_x"]] - first[F["q_x"]]))
        a = np.asarray(policy.act(obs), dtype=float)
        if a[2] >= 0.5:
            return np.array(states), np.array(actions).reshape(-1, 3), True
        c = Concept.NO_BLOCK if step < contact_after else concept
        s = model.sample(s[None], a[None], np.array([int(c)]), rng)[0, 0]
        states.append(s)
        actions.append(a)
    return np.array(states), np.array(actions).reshape(-1, 3), False


def test_toy_concepts_have_the_dynamics_they_are_named_for() -> None:
    model = ToyModel()
    s = np.tile(contact_state(), (N_CONCEPTS, 1))
    a = np.zeros((N_CONCEPTS, 3))
    nxt = model.predict(s, a, np.arange(N_CONCEPTS)).mean
    dx = nxt[:, F["q_x"]] - s[:, F["q_x"]]
    np.testing.assert_allclose(dx, [0.0, 0.0, STEP, 0.7 * STEP])
    np.testing.assert_allclose(nxt[:, F["f_x"]], [0.0, 0.6, 0.1, 0.5])
    assert np.all(nxt[:, F["J_x"]] > s[:, F["J_x"]]), "the finger advances under every concept"


def test_toy_inference_finds_the_concept_that_generated_a_push() -> None:
    model = ToyModel()
    rng = np.random.default_rng(0)
    for concept in Concept:
        s = contact_state()
        buffer = PushBuffer(s)
        for _ in range(4):
            a = np.array([0.0, 0.0, 0.0])
            s = model.sample(s[None], a[None], np.array([int(concept)]), rng)[0, 0]
            buffer.append(a, s)
        belief = ToyInference(model).posterior(buffer)
        assert belief.most_likely == concept and belief.prob(concept) > 0.9, (concept, belief.probs)
