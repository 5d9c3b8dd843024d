"""MCMC inference (PyMC, NUTS) targets the same posterior as the exact engine."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.inference.belief import InferenceConfig, PushBuffer
from jenga_core.inference.exact import ExactInference
from jenga_core.inference.mcmc import MCMCConfig, MCMCInference, rao_blackwell
from tests.jenga_core.inference.toy_model import ToyConceptModel, simulate_push, start_state

SMALL = MCMCConfig(chains=2, draws=1000, tune=300, cores=1, seed=3)
"""Enough draws that the Monte Carlo error stays well under the 0.05 agreement bound. With 400
draws, the largest total variation of PyMC 5.28.5's NUTS to the exact posterior was 0.055, 0.049
and 0.027 at seeds 3, 4 and 5 (0.055 failed CI; the release before passed at seed 3); with 1,000
draws, 0.025 and 0.026 at seeds 3 and 4."""
NB, NM, EM, HM = Concept.NO_BLOCK, Concept.NO_MOVE, Concept.EASY_MOVE, Concept.HARD_MOVE


@pytest.fixture(scope="module", params=["nutpie", "pymc"])
def engines(request: pytest.FixtureRequest) -> tuple[ExactInference, MCMCInference]:
    """Both NUTS implementations sample the same PyMC model."""
    # a wide observation noise so that the toy posteriors are not all one-hot
    config = InferenceConfig(window=2, noise=replace(InferenceConfig().noise, position_sd=0.002, force_sd=0.4))
    model = ToyConceptModel()
    return ExactInference(model, config), MCMCInference(model, config, replace(SMALL, sampler=request.param))


def test_agrees_with_exact_on_toy_pushes(engines: tuple[ExactInference, MCMCInference]) -> None:
    exact, mcmc = engines
    obs = exact.config.observation_std()
    tvs, entropies = [], []
    for seed, concepts in enumerate([[NB, NB, HM], [NB, EM], [NB, NM], [HM, HM]]):
        buffer, _ = simulate_push(concepts, obs, np.random.default_rng(seed))
        p_exact, p_mcmc = exact.posterior(buffer).probs, mcmc.posterior(buffer).probs
        assert abs(p_mcmc.sum() - 1.0) < 1e-9
        tvs.append(0.5 * np.abs(p_exact - p_mcmc).sum())
        entropies.append(-np.sum(p_exact * np.log(np.maximum(p_exact, 1e-300))))
    assert max(entropies) > 0.3, "the check needs at least one ambiguous posterior"
    assert max(tvs) < 0.05, tvs


def test_same_buffer_same_belief_and_uniform_when_empty(engines: tuple[ExactInference, MCMCInference]) -> None:
    _, mcmc = engines
    buffer, _ = simulate_push([NB, HM], mcmc.config.observation_std(), np.random.default_rng(7))
    np.testing.assert_array_equal(mcmc.posterior(buffer).probs, mcmc.posterior(buffer).probs)
    np.testing.assert_allclose(mcmc.posterior(PushBuffer(start_state())).probs, np.full(N_CONCEPTS, 0.25))


def test_rao_blackwell_of_prior_draws_is_the_likelihood_weighting() -> None:
    # with pi drawn from the prior, averaging p(c | pi, y) does not give the posterior; with pi
    # one-hot draws it gives back their frequencies; with pi fixed uniform, softmax(L)
    log_lik = np.array([0.0, -1.0, -2.0, -30.0])
    uniform = rao_blackwell(np.full((5, N_CONCEPTS), 0.25), log_lik)
    np.testing.assert_allclose(uniform, np.exp(log_lik) / np.exp(log_lik).sum())
    one_hot = rao_blackwell(np.eye(N_CONCEPTS)[[0, 0, 1, 3]], log_lik)
    np.testing.assert_allclose(one_hot, [0.5, 0.25, 0.0, 0.25])


def test_bad_config_raises() -> None:
    for bad in ({"chains": 0}, {"draws": 0}, {"tune": -1}, {"cores": 0}, {"target_accept": 1.0}):
        with pytest.raises(ValueError):
            MCMCConfig(**bad)
    with pytest.raises(ValueError):
        MCMCConfig(start_method="thread")  # type: ignore[arg-type]  # a bad value on purpose
    with pytest.raises(ValueError, match="sampler"):
        MCMCConfig(sampler="stan")  # type: ignore[arg-type]  # a bad value on purpose
    engine = MCMCInference(ToyConceptModel(), InferenceConfig(), SMALL)
    with pytest.raises(ValueError, match="finite"):
        engine.sample_weights(np.array([0.0, np.inf, 0.0, 0.0]), seed=0)
