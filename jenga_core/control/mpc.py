"""Sampling-based greedy model predictive control of a push (Supplementary Materials,
"Model Predictive Controller Details").

Each step the controller samples ``samples`` action sequences ``(phi, w)`` over ``horizon``
steps, rolls all of them out at once through a learned :class:`DynamicsModel` (the model's
mean prediction), scores each with the paper's quadratic cost summed over the horizon,

    J = sum_t  qbar_t' Q qbar_t + abar_t' R abar_t + P p_t^2,

and executes the first action of the cheapest sequence (greedy, receding horizon).

Cost units. In SI the terms would be tiny (a 1 mm error squared is 1e-6) and, worse, not
commensurate with the action term (radians). Every length is therefore measured in units of
``length_unit`` (default 1 mm: the push's step length, so one unit is what one step can
change) and the heading in radians (``heading_unit``; over a 1 mm step a heading of ``phi``
moves the finger ``sin(phi) ~ phi`` mm sideways, so a radian of heading and a millimetre of
contact location are lateral motions of the same size):

- ``qbar = ((goal - q_x), q_y, r_g q_theta) / length_unit``: remaining distance to the
  extraction goal along the push, lateral offset, and the rotation as a distance through the
  block's radius of gyration ``r_g = 0.023 m`` (as the paper does);
- ``abar = (delta phi / heading_unit, delta w / length_unit)``: the change of action from the
  step before (the first step's change is from the action last executed);
- ``p / length_unit``: the tower perturbation of the predicted state.

The weights are the paper's: Q = diag(0.3, 0.3, 0.3), R = diag(0.1, 0.1), P = 0.3.

For the HMA controller (:mod:`jenga_core.control.hma`) :func:`plan` rolls out every concept,
weighs the costs by the belief and adds a cost on the predicted probability of "no move";
see :func:`rollout_concepts`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.game.exploration import ExplorationConfig
from jenga_core.models.protocol import DynamicsModel, mean_predictor
from jenga_core.primitives.extract import ExtractConfig
from jenga_core.primitives.push import PushConfig, PushObservation
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM, ActionIndex, StateIndex
from jenga_core.sim.blocks import BlockId
from jenga_core.sim.tower import RADIUS_OF_GYRATION

MIN_SAMPLES = 2
"""Fewest action sequences a decision samples: sequence 0 holds the last action, the others explore."""


@dataclass(frozen=True)
class MPCConfig:
    """The sampling MPC: horizon, sampler and cost (see the module docstring for the units)."""

    horizon: int = 5
    """Look-ahead steps (1 mm each)."""
    samples: int = 64
    """Action sequences sampled and rolled out per decision (one batch)."""
    hold_fraction: float = 0.5
    """Fraction of the sequences that hold one action, drawn uniformly over the allowed range,
    for the whole horizon; the rest are random walks from the action last executed. Sequence 0
    always holds the action last executed."""
    heading_sd: float = 0.08
    """Random-walk spread of the heading per step, radians."""
    contact_sd: float = 0.001
    """Random-walk spread of the contact location per step, metres."""
    max_heading: float = 2.0 * ExplorationConfig().heading_sd
    """Largest |phi| sampled, radians: the range exploration covers (two standard deviations
    of its random headings), where the learned model has data. Allowed the primitive's whole
    range (0.35 rad), the planner pushed at the limit nearly always (median |phi| 0.35 rad over
    450 pushes of 10 games): the model, fitted on |phi| < 0.2, predicted progress there that
    the tower did not give, and blocks came out less often."""
    max_contact: float = 0.006
    """Largest |w| sampled, metres: the contact locations exploration covers
    (``RandomPushPolicy.lateral_range``), inside the face of the narrowest block."""
    start_contact: float = 0.0
    """Contact location of the pre-contact pose, metres (the face's centre)."""
    goal_displacement: float = ExtractConfig().trigger_displacement
    """The goal configuration's q_x (metres): the block out to the extraction trigger; q_y and
    q_theta goals are 0 (straight out of its slot)."""
    q_weights: tuple[float, float, float] = (0.3, 0.3, 0.3)
    """Q on (x, y, r_g theta) errors."""
    r_weights: tuple[float, float] = (0.1, 0.1)
    """R on (delta phi, delta w)."""
    p_weight: float = 0.3
    """P on the tower perturbation p (the HMA controller sets it to 0)."""
    radius_of_gyration: float = RADIUS_OF_GYRATION
    length_unit: float = PushConfig().step_length
    """Metres per cost unit of length (the step length, 1 mm)."""
    heading_unit: float = 1.0
    """Radians per cost unit of heading."""
    seed: int = 0
    """Seed of the sampler's random generator."""

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"MPCConfig.horizon must be >= 1, got {self.horizon}")
        if self.samples < MIN_SAMPLES:
            raise ValueError(f"MPCConfig.samples must be >= {MIN_SAMPLES}, got {self.samples}")
        if not 0.0 <= self.hold_fraction <= 1.0:
            raise ValueError(f"MPCConfig.hold_fraction must be in [0, 1], got {self.hold_fraction}")
        if self.length_unit <= 0 or self.heading_unit <= 0:
            raise ValueError("MPCConfig.length_unit and heading_unit must be > 0")


@dataclass(frozen=True)
class Plan:
    """One decision: the action to execute ``(phi, w, v)`` (3,), the chosen sequence
    ``(horizon, 2)`` of ``(phi, w)``, its cost, every sequence's cost (samples,), and the
    predicted P(no move) along the chosen sequence (horizon,) (NaN without a belief), and the
    concept codes rolled out (empty for a model without concepts)."""

    action: np.ndarray
    sequence: np.ndarray
    cost: float
    costs: np.ndarray
    no_move: np.ndarray
    concepts: np.ndarray


def sample_sequences(previous: np.ndarray, config: MPCConfig, rng: np.random.Generator) -> np.ndarray:
    """Candidate action sequences, shape (samples, horizon, 2) of ``(phi, w)`` (rad, m).

    ``previous`` (2,) is the action last executed. Row 0 holds it; a ``hold_fraction`` of the
    rows hold a uniform draw; the rest random-walk from it. All are clipped to the limits.
    """
    n, h = config.samples, config.horizon
    prev = np.asarray(previous, dtype=float).reshape(2)
    n_hold = round((n - 1) * config.hold_fraction)
    n_walk = n - 1 - n_hold
    hold = np.column_stack(
        [
            rng.uniform(-config.max_heading, config.max_heading, n_hold),
            rng.uniform(-config.max_contact, config.max_contact, n_hold),
        ]
    )
    steps = rng.normal(0.0, 1.0, (n_walk, h, 2)) * np.array([config.heading_sd, config.contact_sd])
    walk = prev + np.cumsum(steps, axis=1)
    seqs = np.concatenate(
        [np.broadcast_to(prev, (1, h, 2)), np.broadcast_to(hold[:, None, :], (n_hold, h, 2)), walk], axis=0
    )
    limits = np.array([config.max_heading, config.max_contact])
    return np.clip(seqs, -limits, limits)


def _actions(pairs: np.ndarray) -> np.ndarray:
    """``(phi, w)`` rows (n, 2) -> model actions (n, 3) with v = 0 (pushing)."""
    out = np.zeros((pairs.shape[0], ACTION_DIM))
    out[:, ActionIndex.PHI] = pairs[:, 0]
    out[:, ActionIndex.W] = pairs[:, 1]
    return out


def rollout_fixed(
    model: DynamicsModel, state: np.ndarray, sequences: np.ndarray, concept: Concept | None
) -> np.ndarray:
    """Mean-prediction rollouts of every sequence under one concept (or none, for models
    that ignore concepts): predicted states (samples, horizon, 9), one model call per step."""
    n, h, _ = sequences.shape
    s = np.broadcast_to(np.asarray(state, dtype=float).reshape(STATE_DIM), (n, STATE_DIM)).copy()
    codes = None if concept is None else np.full(n, int(concept))
    out = np.empty((n, h, STATE_DIM))
    mean_of = mean_predictor(model)
    for t in range(h):
        s = mean_of(s, _actions(sequences[:, t]), codes)
        out[:, t] = s
    return out


def rollout_concepts(
    model: DynamicsModel,
    state: np.ndarray,
    sequences: np.ndarray,
    probs: np.ndarray,
    observation_var: np.ndarray | float,
    *,
    reference: np.ndarray | None = None,
    min_prob: float = 0.0,
    floor: float = 1e-6,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rollouts of every sequence under each concept, and the predicted belief in "no move".

    Each concept ``c`` with ``probs[c] >= min_prob`` (and always the most likely one) is a
    hypothesis of what the block is: its rollout is the model's mean prediction under ``c``
    from ``state`` (one model call of hypotheses x samples rows a step). Hypotheses below
    ``min_prob`` are dropped and the others' weights renormalised: they would weigh that
    little in the costs, and the model calls are the controller's cost.

    What a predicted step *looks like* is judged against templates: each concept's predicted
    state change for the reference action (default: a straight push, ``phi = 0``, at the first
    sequence's contact location) from ``state`` (4 rows, one call). Along each hypothesis'
    rollout a belief, starting from ``probs`` (4,), is updated by Bayes' rule with each
    template's Gaussian likelihood of the predicted change (the template's predictive variance
    plus ``observation_var`` (9,), as inference weighs an observed transition; the templates are
    computed once, from ``state``, and used for every step of the horizon; there is no
    transition between concepts, only the ``floor`` on each probability). The predicted P(no
    move) after step t is the average of that belief over the hypotheses, weighted by ``probs``:
    it rises for actions under which a block believed to move would behave like a stuck one.
    (Comparing a rollout with the model's predictions for the *same* action instead would leave
    the belief where it is whenever the concepts predict the same motion: an action that jams a
    moving block would go unpunished.)

    Returns the hypotheses' concept codes (m,) and weights (m,) (summing to 1), their states
    (m, samples, horizon, 9), and the predicted P(no move) after each step (samples, horizon).
    ``floor`` keeps every probability above zero.
    """
    n, h, _ = sequences.shape
    k = N_CONCEPTS
    prior = np.asarray(probs, dtype=float).reshape(k)
    hyp = np.flatnonzero((prior >= min_prob) | (np.arange(k) == np.argmax(prior)))
    m = len(hyp)
    b0 = prior[hyp] / prior[hyp].sum()
    s0 = np.asarray(state, dtype=float).reshape(STATE_DIM)
    ref = np.array([0.0, sequences[0, 0, 1]]) if reference is None else np.asarray(reference, dtype=float)
    template = model.predict(np.tile(s0, (k, 1)), np.tile(_actions(ref.reshape(1, 2)), (k, 1)), np.arange(k))
    t_delta = template.mean - s0  # (k, 9)
    t_var = template.std**2 + observation_var
    t_norm = np.sum(np.log(t_var), axis=-1)  # (k,)
    s = np.tile(s0, (m * n, 1))
    logb = np.broadcast_to(np.log(np.maximum(prior, floor)), (m, n, k)).copy()  # hypothesis, sample, concept
    codes = np.repeat(hyp, n)
    states = np.empty((m, n, h, STATE_DIM))
    no_move = np.empty((n, h))
    mean_of = mean_predictor(model)
    acts = np.tile(_actions(sequences.reshape(n * h, 2)).reshape(n, h, ACTION_DIM), (m, 1, 1))
    for t in range(h):
        mean = mean_of(s, acts[:, t], codes)
        delta = (mean - s).reshape(m, n, 1, STATE_DIM)
        r = delta - t_delta  # (hypothesis, n, concept, 9)
        logb += -0.5 * (np.sum(r * r / t_var, axis=-1) + t_norm)  # 2 pi cancels
        logb -= logb.max(axis=2, keepdims=True)
        b = np.exp(logb)
        b /= b.sum(axis=2, keepdims=True)
        logb = np.log(np.maximum(b, floor))
        s = mean
        states[:, :, t] = mean.reshape(m, n, STATE_DIM)
        no_move[:, t] = b0 @ b[:, :, int(Concept.NO_MOVE)]
    return hyp, b0, states, no_move


def sequence_costs(
    states: np.ndarray, sequences: np.ndarray, previous: np.ndarray, config: MPCConfig, p_weight: float
) -> np.ndarray:
    """The quadratic cost of each rollout summed over the horizon, (samples,).

    ``states`` (samples, horizon, 9) predicted states, ``sequences`` (samples, horizon, 2),
    ``previous`` (2,) the action last executed; units as in the module docstring.
    """
    u = config.length_unit
    qx = (config.goal_displacement - states[..., StateIndex.Q_X]) / u
    qy = states[..., StateIndex.Q_Y] / u
    qt = config.radius_of_gyration * states[..., StateIndex.Q_THETA] / u
    q1, q2, q3 = config.q_weights
    cost = q1 * qx**2 + q2 * qy**2 + q3 * qt**2
    prev = np.broadcast_to(np.asarray(previous, dtype=float).reshape(1, 1, 2), (sequences.shape[0], 1, 2))
    da = np.diff(np.concatenate([prev, sequences], axis=1), axis=1)
    r1, r2 = config.r_weights
    cost = cost + r1 * (da[..., 0] / config.heading_unit) ** 2 + r2 * (da[..., 1] / u) ** 2
    if p_weight:
        cost = cost + p_weight * (states[..., StateIndex.P] / u) ** 2
    return np.asarray(cost.sum(axis=1))


def hold_cost(state: np.ndarray, config: MPCConfig, p_weight: float) -> float:
    """The cost of holding still over the horizon from ``state`` (9,): the state's quadratic cost
    once a step, with no change of action and no no-move cost (a retraction, which ends the
    push where it is, scored as :func:`plan` scores a push)."""
    states = np.broadcast_to(np.asarray(state, dtype=float).reshape(1, 1, STATE_DIM), (1, config.horizon, STATE_DIM))
    still = np.zeros((1, config.horizon, 2))
    return float(sequence_costs(states, still, np.zeros(2), config, p_weight)[0])


def plan(
    model: DynamicsModel,
    state: np.ndarray,
    previous: np.ndarray,
    config: MPCConfig,
    rng: np.random.Generator,
    *,
    concept: Concept | None = None,
    probs: np.ndarray | None = None,
    observation_var: np.ndarray | float = 0.0,
    no_move_weight: float = 0.0,
    p_weight: float | None = None,
    min_prob: float = 0.0,
) -> Plan:
    """One greedy MPC decision from ``state`` (9,), having last executed ``previous`` (2,).

    Without ``probs`` the rollouts use ``concept`` (None for models without concepts). With
    ``probs`` (4,) every concept of probability ``>= min_prob`` is rolled out
    (:func:`rollout_concepts`), a sequence's cost is the belief-weighted mean of its cost under
    each, and ``no_move_weight`` times the predicted P(no move), summed over the horizon, is added.
    ``p_weight`` overrides ``config.p_weight``.
    """
    seqs = sample_sequences(previous, config, rng)
    weight_p = config.p_weight if p_weight is None else p_weight
    if probs is None:
        states = rollout_fixed(model, state, seqs, concept)
        no_move = np.full(seqs.shape[:2], np.nan)
        codes = np.array([], dtype=int) if concept is None else np.array([int(concept)])
        costs = sequence_costs(states, seqs, previous, config, weight_p)
    else:
        codes, weights, by_concept, no_move = rollout_concepts(
            model, state, seqs, probs, observation_var, min_prob=min_prob
        )
        costs = sum(
            (
                w * sequence_costs(states, seqs, previous, config, weight_p)
                for w, states in zip(weights, by_concept, strict=True)
            ),
            start=np.zeros(len(seqs)),
        )
        if no_move_weight:
            costs = costs + no_move_weight * no_move.sum(axis=1)
    best = int(np.argmin(costs))
    action = np.array([seqs[best, 0, 0], seqs[best, 0, 1], 0.0])
    return Plan(action, seqs[best].copy(), float(costs[best]), costs, no_move[best].copy(), codes)


class MPCPolicy:
    """The paper's non-HMA model-based controller as a :class:`~jenga_core.primitives.push.PushPolicy`:
    Q, R and the P perturbation term, rollouts under one fixed ``concept`` (None for models
    that ignore concepts), no belief. It never retracts by choice (the push primitive's force
    limit does). Deterministic for a given ``config.seed`` and sequence of calls."""

    def __init__(self, model: DynamicsModel, config: MPCConfig | None = None, concept: Concept | None = None) -> None:
        if model.uses_concepts and concept is None:
            raise ValueError("a model that uses concepts needs a concept to roll out with")
        self.model = model
        self.config = config or MPCConfig()
        self.concept = concept
        self.rng = np.random.default_rng(self.config.seed)
        self._previous = np.array([0.0, self.config.start_contact])
        self.plans: list[Plan] = []

    def start(self, block: BlockId) -> float:
        self._previous = np.array([0.0, self.config.start_contact])
        self.plans = []
        return self.config.start_contact

    def act(self, obs: PushObservation) -> np.ndarray:
        p = plan(self.model, obs.state, self._previous, self.config, self.rng, concept=self.concept)
        self.plans.append(p)
        self._previous = p.action[:2].copy()
        return p.action
