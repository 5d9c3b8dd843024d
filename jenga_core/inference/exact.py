"""Exact inference over the pushed block's concept: the concept is discrete, so enumerate it.

The shared inference model (:mod:`~jenga_core.inference.belief`): the concept ``c`` is constant
over the last ``window`` transitions; concept weights ``pi ~ Dirichlet(concentration / 4)``;
each observed transition ``y_t -> y_{t+1}`` is Gaussian under the dynamics model's predictive
for ``c`` with the observation noise variance added. With a symmetric Dirichlet the marginal
prior over ``c`` is uniform, so the posterior is ``softmax_c(L_c)`` with ``L_c`` the window's
log-likelihood under ``c``: one vectorised ``predict`` call (4 concepts x window rows) and a
log-sum-exp.

:class:`FilteredInference` is a variant (not the shared model): a hidden Markov model over the
whole push with a sticky transition between concepts, filtered forward.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS
from jenga_core.inference.belief import Belief, InferenceConfig, PushBuffer
from jenga_core.models.protocol import DynamicsModel
from jenga_core.primitives.records import STATE_DIM


@dataclass(frozen=True)
class ConceptEvidence:
    """What the observations say about each concept.

    ``step_log_likelihood`` (4, w): log density of each of the last ``w`` observed transitions
    under each concept (observation noise included); ``log_likelihood`` (4,) its sum over the
    window, ``L_c``; ``pred_mean`` / ``pred_std`` (4, 9): each concept's one-step prediction of
    the current state (from the previous observation; the model's own spread, without the
    observation noise), STATE_FIELDS order, SI units.
    """

    step_log_likelihood: np.ndarray
    log_likelihood: np.ndarray
    pred_mean: np.ndarray
    pred_std: np.ndarray


def _predict_all(
    model: DynamicsModel, states: np.ndarray, actions: np.ndarray, min_std: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each concept's prediction for each row: mean and std (4, n, 9), one ``predict`` call."""
    n = len(states)
    concepts = np.repeat(np.arange(N_CONCEPTS), n)
    pred = model.predict(np.tile(states, (N_CONCEPTS, 1)), np.tile(actions, (N_CONCEPTS, 1)), concepts)
    mean = np.asarray(pred.mean, dtype=float)
    std = np.asarray(pred.std, dtype=float)
    expected = (N_CONCEPTS * n, STATE_DIM)
    if mean.shape != expected or std.shape != expected:
        raise ValueError(f"model.predict returned mean {mean.shape} and std {std.shape}, expected {expected}")
    if not (np.isfinite(mean).all() and np.isfinite(std).all()) or (std < 0).any():
        raise ValueError("model.predict returned non-finite values or a negative std")
    return mean.reshape(N_CONCEPTS, n, STATE_DIM), np.maximum(std, min_std).reshape(N_CONCEPTS, n, STATE_DIM)


def _gaussian_log_density(observed: np.ndarray, mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Sum over the last axis of independent Gaussian log densities."""
    r = observed - mean
    return np.asarray(-0.5 * np.sum(r * r / var + np.log(2.0 * np.pi * var), axis=-1))


def concept_evidence(model: DynamicsModel, buffer: PushBuffer, config: InferenceConfig) -> ConceptEvidence:
    """The per-concept log-likelihoods of the buffer's last ``config.window`` transitions.

    Raises ValueError on an empty buffer or a model whose predictions have the wrong shape.
    """
    if len(buffer) == 0:
        raise ValueError("concept_evidence needs at least one observed transition")
    states, actions, nexts = buffer.window(config.window)
    mean, std = _predict_all(model, states, actions, config.min_std)
    var = std**2 + config.observation_std() ** 2
    step_ll = _gaussian_log_density(nexts[None, :, :], mean, var)
    return ConceptEvidence(
        step_log_likelihood=step_ll,
        log_likelihood=step_ll.sum(axis=1),
        pred_mean=mean[:, -1, :],
        pred_std=std[:, -1, :],
    )


def normalise_log(log_weights: np.ndarray) -> np.ndarray:
    """``exp(log_weights)`` normalised over the last axis, by log-sum-exp (stable)."""
    shifted = log_weights - np.max(log_weights, axis=-1, keepdims=True)
    w = np.exp(shifted)
    return np.asarray(w / np.sum(w, axis=-1, keepdims=True))


def fuse_state(
    evidence: ConceptEvidence, probs: np.ndarray, observed: np.ndarray, obs_std: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Estimate of the current true state (mean, std; (9,) each).

    Under concept ``c`` the state's prior is the model's one-step prediction
    ``N(pred_mean_c, pred_std_c^2)``; the observation ``observed = state + N(0, obs_std^2)``
    updates it (Gaussian product); the result is the ``probs``-weighted mixture of the four
    posteriors, moment-matched to one Gaussian.
    """
    prior_var = evidence.pred_std**2
    obs_var = obs_std**2
    post_var = 1.0 / (1.0 / prior_var + 1.0 / obs_var)
    post_mean = post_var * (evidence.pred_mean / prior_var + observed / obs_var)
    p = probs[:, None]
    mean = np.sum(p * post_mean, axis=0)
    second = np.sum(p * (post_var + post_mean**2), axis=0)
    return mean, np.sqrt(np.maximum(second - mean**2, 0.0))


class ExactInference:
    """The exact posterior of the shared inference model (a :class:`ConceptInference`)."""

    def __init__(self, model: DynamicsModel, config: InferenceConfig | None = None) -> None:
        if not model.uses_concepts:
            raise ValueError("concept inference needs a model whose predictions depend on the concept")
        self.model = model
        self.config = config if config is not None else InferenceConfig()
        self._obs_std = self.config.observation_std()

    def evidence(self, buffer: PushBuffer) -> ConceptEvidence:
        """The per-concept log-likelihoods this engine's posterior is computed from."""
        return concept_evidence(self.model, buffer, self.config)

    def posterior(self, buffer: PushBuffer) -> Belief:
        """``P(c | last window of the buffer)`` (4,) and the current state's estimate."""
        if len(buffer) == 0:
            return Belief.uniform(buffer.last_state, self._obs_std)
        evidence = self.evidence(buffer)
        probs = normalise_log(evidence.log_likelihood)
        mean, std = fuse_state(evidence, probs, buffer.last_state, self._obs_std)
        return Belief(probs, mean, std)


@dataclass(frozen=True)
class FilterConfig:
    """The sticky transition of :class:`FilteredInference`."""

    stay: float = 0.9
    """Probability that the concept stays the same from one transition to the next; the rest
    is shared evenly among the other three concepts."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.stay <= 1.0:
            raise ValueError(f"FilterConfig.stay must be in [0, 1], got {self.stay}")

    def transition(self) -> np.ndarray:
        """Transition matrix (4, 4), row = from, column = to."""
        off = (1.0 - self.stay) / (N_CONCEPTS - 1)
        return np.full((N_CONCEPTS, N_CONCEPTS), off) + np.eye(N_CONCEPTS) * (self.stay - off)


class FilteredInference:
    """A hidden-Markov variant (not the shared model): the concept may change between
    transitions with the sticky :class:`FilterConfig` transition; filtered forward over every
    transition of the buffer from a uniform start (``config.window`` is not used). Costs one
    ``predict`` call over 4 x T rows per update."""

    def __init__(
        self, model: DynamicsModel, config: InferenceConfig | None = None, filter_config: FilterConfig | None = None
    ) -> None:
        if not model.uses_concepts:
            raise ValueError("concept inference needs a model whose predictions depend on the concept")
        self.model = model
        self.config = config if config is not None else InferenceConfig()
        self.filter_config = filter_config if filter_config is not None else FilterConfig()
        self._obs_std = self.config.observation_std()
        self._transition = self.filter_config.transition()

    def posterior(self, buffer: PushBuffer) -> Belief:
        """``P(c_T | y_0 .. y_T)`` (4,) for the latest transition and the current state's estimate."""
        if len(buffer) == 0:
            return Belief.uniform(buffer.last_state, self._obs_std)
        evidence = concept_evidence(self.model, buffer, replace(self.config, window=len(buffer)))
        log_alpha = np.full(N_CONCEPTS, -np.log(N_CONCEPTS)) + evidence.step_log_likelihood[:, 0]
        for t in range(1, evidence.step_log_likelihood.shape[1]):
            m = log_alpha.max()
            with np.errstate(divide="ignore"):  # a concept the transition cannot reach: log 0
                predicted = np.log(np.exp(log_alpha - m) @ self._transition) + m
            log_alpha = predicted + evidence.step_log_likelihood[:, t]
        probs = normalise_log(log_alpha)
        mean, std = fuse_state(evidence, probs, buffer.last_state, self._obs_std)
        return Belief(probs, mean, std)
