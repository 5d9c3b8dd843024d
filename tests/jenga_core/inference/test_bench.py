"""The inference bench: both engines on every prefix of recorded pushes, latency and agreement."""

from __future__ import annotations

import numpy as np
import pytest

from jenga_core.bench.inference import bench_inference, pick_pushes
from jenga_core.concepts.concept import Concept
from jenga_core.inference.belief import InferenceConfig, noisy_buffer
from jenga_core.inference.mcmc import MCMCConfig
from jenga_core.models.transitions import TransitionSet
from tests.jenga_core.inference.toy_model import ToyConceptModel, simulate_push

NB, HM = Concept.NO_BLOCK, Concept.HARD_MOVE


def _recorded(n_pushes: int) -> TransitionSet:
    rng = np.random.default_rng(5)
    parts = [simulate_push([NB, NB, HM, HM], InferenceConfig().observation_std(), rng)[1] for _ in range(n_pushes)]
    return TransitionSet.from_arrays(
        np.concatenate([p.states for p in parts]),
        np.concatenate([p.actions for p in parts]),
        np.concatenate([p.next_states for p in parts]),
        push=np.repeat(np.arange(n_pushes), 4),
        step=np.tile(np.arange(4), n_pushes),
    )


def test_noisy_buffer_follows_the_recorded_push() -> None:
    data = _recorded(2)
    push = data.take(data.push == 1)
    obs = InferenceConfig().observation_std()
    buffer = noisy_buffer(push.take(np.array([3, 1, 0, 2])), obs, np.random.default_rng(0))  # any row order
    assert len(buffer) == 4
    z = (buffer.states - np.concatenate([push.states[:1], push.next_states])) / obs
    assert 0.3 < z.std() < 2.0  # noise at the sensor level, rows in step order
    np.testing.assert_array_equal(buffer.actions, push.actions)
    with pytest.raises(ValueError, match="one push"):
        noisy_buffer(data, obs, np.random.default_rng(0))
    assert len(pick_pushes(data, 2, np.random.default_rng(0), min_steps=4)) == 2
    with pytest.raises(ValueError):
        pick_pushes(data, 3, np.random.default_rng(0))


def test_bench_reports_agreement_and_latency() -> None:
    data = _recorded(2)
    pushes = [data.take(data.push == p) for p in (0, 1)]
    result = bench_inference(
        ToyConceptModel(), pushes, mcmc=MCMCConfig(chains=1, draws=300, tune=150, cores=1), max_steps=2
    )
    assert result.updates == 4 and result.pushes == 2
    assert 0.0 < result.exact_ms_median <= result.exact_ms_p95
    assert 0.0 < result.mcmc_ms_median <= result.mcmc_ms_p95
    assert 0.0 <= result.tv_mean <= result.tv_max < 0.1
    assert result.argmax_agreement == 1.0
    with pytest.raises(ValueError):
        bench_inference(ToyConceptModel(), [], max_steps=3)
