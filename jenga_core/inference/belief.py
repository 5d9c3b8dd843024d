"""What inference works on and what it returns: the push's observation buffer and the belief.

Every inference engine (:mod:`~jenga_core.inference.exact`, :mod:`~jenga_core.inference.mcmc`)
implements :class:`ConceptInference` and targets the same posterior (:class:`InferenceConfig`):
the concept ``c`` of the pushed block is taken as constant over the last ``window`` transitions
of the buffer, with a symmetric Dirichlet prior over concept weights, and each observed
transition ``y_t -> y_{t+1}`` under the dynamics model's predictive distribution for ``c``
widened by the sensors' observation noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.push import PushConfig
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM, STATE_FIELDS
from jenga_core.sim.blocks import TowerConfig
from jenga_core.sim.sensing import NoiseConfig


def observation_noise(
    noise: NoiseConfig,
    sample_period: float = PushConfig().step_length / PushConfig().speed,
    perturbation_blocks: int = 3 * TowerConfig().layers - 1,
) -> np.ndarray:
    """Standard deviation (9,) of each state component's observation error, STATE_FIELDS order.

    Block position (q_x, q_y, q_z) from the camera, rotation q_theta likewise; the force
    after the sensor's first-order low-pass filter (white noise of ``force_sd`` sampled every
    ``sample_period`` seconds keeps ``sqrt(alpha / (2 - alpha))`` of its spread); the tower
    perturbation p is an average over the camera poses of ``perturbation_blocks`` blocks (all
    but the pushed one of an 18-layer tower); the robot's pose J from forward kinematics.
    """
    if noise.force_cutoff > 0:
        alpha = sample_period / (sample_period + 1.0 / (2.0 * np.pi * noise.force_cutoff))
        force = noise.force_sd * np.sqrt(alpha / (2.0 - alpha))
    else:
        force = noise.force_sd
    by_field = {
        "q_x": noise.position_sd,
        "q_y": noise.position_sd,
        "q_z": noise.position_sd,
        "q_theta": noise.yaw_sd,
        "f_x": force,
        "f_y": force,
        "p": noise.position_sd / np.sqrt(perturbation_blocks),
        "J_x": noise.finger_sd,
        "J_y": noise.finger_sd,
    }
    return np.array([by_field[name] for name in STATE_FIELDS])


@dataclass(frozen=True)
class InferenceConfig:
    """The inference model shared by every engine."""

    window: int = 4
    """Transitions (most recent) over which the concept is taken as constant."""
    concentration: float = 0.7
    """Symmetric Dirichlet concentration of the prior over concept weights (per concept:
    ``concentration / N_CONCEPTS``): small, so a draw is close to one-hot, as in the paper."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """The sensors' noise; its variance is added to the model's predictive variance."""
    min_std: float = 1e-6
    """Floor on every standard deviation (SI units), against degenerate predictions."""

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"InferenceConfig.window must be >= 1, got {self.window}")
        if self.concentration <= 0:
            raise ValueError(f"InferenceConfig.concentration must be > 0, got {self.concentration}")

    def observation_std(self) -> np.ndarray:
        """Observation noise standard deviations (9,), floored at ``min_std``."""
        return np.maximum(observation_noise(self.noise), self.min_std)


@dataclass(frozen=True)
class Belief:
    """The posterior after a buffer: ``probs`` (4,) over :class:`Concept` (sums to 1), and the
    estimate of the current true state ``state_mean`` / ``state_std`` (9,), STATE_FIELDS order."""

    probs: np.ndarray
    state_mean: np.ndarray
    state_std: np.ndarray

    @property
    def most_likely(self) -> Concept:
        return Concept(int(np.argmax(self.probs)))

    def prob(self, concept: Concept) -> float:
        return float(self.probs[int(concept)])

    @classmethod
    def uniform(cls, state: np.ndarray, state_std: np.ndarray) -> Belief:
        """The prior belief before any transition has been seen."""
        return cls(np.full(N_CONCEPTS, 1.0 / N_CONCEPTS), np.asarray(state, dtype=float), np.asarray(state_std))


class PushBuffer:
    """The observations of one push so far: observed states ``y_0 .. y_T`` (T+1, 9) and the
    actions ``a_0 .. a_{T-1}`` (T, 3) taken between them (push frame, SI units)."""

    def __init__(self, first_state: np.ndarray) -> None:
        first = np.asarray(first_state, dtype=float).reshape(STATE_DIM)
        if not np.isfinite(first).all():
            raise ValueError(f"observed state has non-finite values: {first.tolist()}")
        self._states: list[np.ndarray] = [first]
        self._actions: list[np.ndarray] = []

    def append(self, action: np.ndarray, next_state: np.ndarray) -> None:
        """Add the action taken and the state observed after it."""
        a = np.asarray(action, dtype=float).reshape(ACTION_DIM)
        y = np.asarray(next_state, dtype=float).reshape(STATE_DIM)
        if not (np.isfinite(a).all() and np.isfinite(y).all()):
            raise ValueError("action and observed state must be finite")
        self._actions.append(a)
        self._states.append(y)

    def __len__(self) -> int:
        """Transitions observed (T)."""
        return len(self._actions)

    @property
    def states(self) -> np.ndarray:
        return np.array(self._states)

    @property
    def actions(self) -> np.ndarray:
        return np.array(self._actions).reshape(-1, ACTION_DIM)

    @property
    def last_state(self) -> np.ndarray:
        return self._states[-1]

    def prefix(self, transitions: int) -> PushBuffer:
        """A new buffer with only the first ``transitions`` transitions (0 .. len(self))."""
        if not 0 <= transitions <= len(self):
            raise ValueError(f"prefix needs 0 <= transitions <= {len(self)}, got {transitions}")
        out = PushBuffer(self._states[0])
        out._states = list(self._states[: transitions + 1])
        out._actions = list(self._actions[:transitions])
        return out

    def window(self, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last ``size`` transitions (fewer at the start): states (w, 9), actions (w, 3),
        next states (w, 9)."""
        t = len(self._actions)
        lo = max(0, t - size)
        states = np.array(self._states[lo:t]).reshape(-1, STATE_DIM)
        actions = np.array(self._actions[lo:t]).reshape(-1, ACTION_DIM)
        nexts = np.array(self._states[lo + 1 : t + 1]).reshape(-1, STATE_DIM)
        return states, actions, nexts


class ConceptInference(Protocol):
    """An inference engine: the belief over the pushed block's concept after a buffer."""

    config: InferenceConfig

    def posterior(self, buffer: PushBuffer) -> Belief:
        """The belief given every observation in ``buffer`` (uniform when it has none)."""
        ...


class OnlineBelief:
    """The belief over a push's concept, kept up to date one step at a time: for watching a
    push that something else steers (an exploration in the dashboard, a replay).

    :meth:`step` takes each step's observed state (9,) before its action and the action (3,)
    taken; a new ``push`` key starts a new buffer. Returns the belief after the transitions
    seen so far (uniform at the first step of a push).
    """

    def __init__(self, inference: ConceptInference) -> None:
        self.inference = inference
        self._push: object = None
        self._buffer: PushBuffer | None = None
        self._action: np.ndarray | None = None

    def step(self, push: object, state: np.ndarray, action: np.ndarray) -> Belief:
        if push != self._push or self._buffer is None or self._action is None:
            self._push, self._buffer = push, PushBuffer(state)
        else:
            self._buffer.append(self._action, state)
        self._action = np.asarray(action, dtype=float).copy()
        return self.inference.posterior(self._buffer)


def noisy_buffer(push: TransitionSet, obs_std: np.ndarray, rng: np.random.Generator) -> PushBuffer:
    """The buffer a robot would see for one recorded push (its rows in step order): every
    observed state is the recorded state plus Gaussian noise of ``obs_std`` (9,)."""
    if len(push) == 0:
        raise ValueError("noisy_buffer needs a push with at least one transition")
    if len(np.unique(push.push)) != 1:
        raise ValueError("noisy_buffer needs the rows of exactly one push")
    order = np.argsort(push.step, kind="stable")
    states = np.concatenate([push.states[order[:1]], push.next_states[order]])
    observed = states + obs_std * rng.standard_normal(states.shape)
    buffer = PushBuffer(observed[0])
    for action, y in zip(push.actions[order], observed[1:], strict=True):
        buffer.append(action, y)
    return buffer
