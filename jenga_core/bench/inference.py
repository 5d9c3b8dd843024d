"""``jenga bench inference``: latency of the exact and MCMC engines per update, and how far apart
their beliefs are, on the same recorded pushes seen through noisy sensors.

Every prefix of each push (1 .. ``max_steps`` transitions) is one update; both engines get the
same buffer. The empty prefix is left out (both return the uniform prior without work).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from jenga_core.inference.belief import ConceptInference, InferenceConfig, PushBuffer, noisy_buffer
from jenga_core.inference.exact import ExactInference
from jenga_core.inference.mcmc import MCMCConfig, MCMCInference
from jenga_core.models.protocol import DynamicsModel
from jenga_core.models.transitions import TransitionSet


@dataclass(frozen=True)
class InferenceBench:
    """``exact_ms_*`` / ``mcmc_ms_*``: wall time of one ``posterior`` call (median, 95th
    percentile), milliseconds; the MCMC figures leave out the first update (graph build and
    PyTensor compile), reported as ``mcmc_first_s``. ``tv_mean`` / ``tv_max``: total-variation
    distance between the two engines' beliefs over all updates; ``argmax_agreement``: fraction
    of updates where both pick the same concept. Targets: exact < 2 ms, mean TV < 0.05."""

    pushes: int
    updates: int
    window: int
    chains: int
    draws: int
    tune: int
    cores: int
    exact_ms_median: float
    exact_ms_p95: float
    mcmc_ms_median: float
    mcmc_ms_p95: float
    mcmc_first_s: float
    tv_mean: float
    tv_max: float
    argmax_agreement: float


def pick_pushes(
    data: TransitionSet, n_pushes: int, rng: np.random.Generator, min_steps: int = 1
) -> list[TransitionSet]:
    """``n_pushes`` distinct pushes of ``data`` with at least ``min_steps`` samples, drawn at random."""
    ids = [p for p in data.push_ids() if np.sum(data.push == p) >= min_steps]
    if len(ids) < n_pushes:
        raise ValueError(f"asked for {n_pushes} pushes of >= {min_steps} samples, the data has {len(ids)}")
    chosen = rng.choice(np.array(ids), size=n_pushes, replace=False)
    return [data.take(data.push == p) for p in chosen]


def _timed(engine: ConceptInference, buffer: PushBuffer) -> tuple[np.ndarray, float]:
    t0 = time.perf_counter()
    probs = engine.posterior(buffer).probs
    return probs, time.perf_counter() - t0


def bench_inference(
    model: DynamicsModel,
    pushes: Sequence[TransitionSet | PushBuffer],
    *,
    config: InferenceConfig | None = None,
    mcmc: MCMCConfig | None = None,
    max_steps: int = 8,
    seed: int = 0,
) -> InferenceBench:
    """Run both engines on every prefix (up to ``max_steps`` transitions) of each push.

    ``pushes``: recorded pushes (one push's rows each; sensor noise at ``config.noise`` is
    added with a generator seeded by ``seed``) or ready buffers. With the paper's MCMC settings
    (the default :class:`MCMCConfig`) an MCMC update takes seconds: keep the workload small
    (e.g. 3 pushes x 8 steps).
    """
    if not pushes:
        raise ValueError("bench_inference needs at least one push")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    config = config if config is not None else InferenceConfig()
    mcmc = mcmc if mcmc is not None else MCMCConfig()
    rng = np.random.default_rng(seed)
    obs_std = config.observation_std()
    buffers = [p if isinstance(p, PushBuffer) else noisy_buffer(p, obs_std, rng) for p in pushes]
    exact = ExactInference(model, config)
    sampler = MCMCInference(model, config, mcmc)
    exact_s: list[float] = []
    mcmc_s: list[float] = []
    tv: list[float] = []
    agree: list[bool] = []
    for buffer in buffers:
        for t in range(1, min(max_steps, len(buffer)) + 1):
            prefix = buffer.prefix(t)
            p_exact, dt_exact = _timed(exact, prefix)
            p_mcmc, dt_mcmc = _timed(sampler, prefix)
            exact_s.append(dt_exact)
            mcmc_s.append(dt_mcmc)
            tv.append(0.5 * float(np.abs(p_exact - p_mcmc).sum()))
            agree.append(int(np.argmax(p_exact)) == int(np.argmax(p_mcmc)))
    if not tv:
        raise ValueError("the pushes have no transitions")
    exact_ms = 1e3 * np.array(exact_s)
    warm_ms = 1e3 * np.array(mcmc_s[1:] if len(mcmc_s) > 1 else mcmc_s)
    return InferenceBench(
        pushes=len(buffers),
        updates=len(tv),
        window=config.window,
        chains=mcmc.chains,
        draws=mcmc.draws,
        tune=mcmc.tune,
        cores=min(mcmc.cores, mcmc.chains),
        exact_ms_median=float(np.median(exact_ms)),
        exact_ms_p95=float(np.percentile(exact_ms, 95)),
        mcmc_ms_median=float(np.median(warm_ms)),
        mcmc_ms_p95=float(np.percentile(warm_ms, 95)),
        mcmc_first_s=mcmc_s[0],
        tv_mean=float(np.mean(tv)),
        tv_max=float(np.max(tv)),
        argmax_agreement=float(np.mean(agree)),
    )
