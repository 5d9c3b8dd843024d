"""Inference over the pushed block's concept by MCMC, as the paper does it: PyMC, NUTS.

The same posterior as :class:`~jenga_core.inference.exact.ExactInference` (the shared model of
:mod:`~jenga_core.inference.belief`): concept weights ``pi ~ Dirichlet(concentration / 4)``
(a Dirichlet-process-style prior whose draws are close to one-hot) and the concept marginalised
in the likelihood, ``log p(y | pi) = logsumexp_c(log pi_c + L_c)`` (a ``pm.Potential``; an
explicit Categorical latent mixes ten times slower). The dynamics model is fixed during
inference, so the per-concept window log-likelihoods ``L_c`` (4,) are computed in NumPy from
``model.predict`` and fed to a tiny PyMC graph through a ``pm.Data`` container: the graph and
its NUTS step are built and compiled once per engine and reused on every update.

Two NUTS implementations sample the same PyMC model: nutpie (Rust, the default: about 0.7 s an
update at the paper's settings on 2 cores, where the paper's PyMC3 took 0.5 s on 4) and PyMC's
own (``sampler="pymc"``: about 30 s an update here, its Python loop costs ~2 ms a draw). nutpie
compiles the graph once and swaps the data in (``with_data``) for each update.

The posterior over ``c`` is Rao-Blackwellised: the mean over draws of
``pi_c exp(L_c) / sum_k pi_k exp(L_k)``. The current state's estimate is the same Gaussian
fusion as the exact engine's (:func:`~jenga_core.inference.exact.fuse_state`), weighted by the
MCMC belief; the latent state is not sampled (its marginal would not change ``P(c | y)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from jenga_core.concepts.concept import N_CONCEPTS
from jenga_core.inference.belief import Belief, InferenceConfig, PushBuffer
from jenga_core.inference.exact import concept_evidence, fuse_state
from jenga_core.models.protocol import DynamicsModel

StartMethod = Literal["fork", "forkserver", "spawn"]
Sampler = Literal["nutpie", "pymc"]


@dataclass(frozen=True)
class MCMCConfig:
    """NUTS settings; the defaults are the paper's (4 chains x 3000 draws after 500 tuning)."""

    chains: int = 4
    draws: int = 3000
    """Draws kept per chain."""
    tune: int = 500
    """Tuning (burn-in) iterations per chain, discarded."""
    cores: int = 1
    """Processes running chains in parallel (1: sequential in this process, no fork); the paper
    ran its 4 chains on 4 CPUs (``jenga bench inference`` uses as many cores as there are, up to
    the chains)."""
    start_method: StartMethod = "fork"
    """How chain processes start when ``cores > 1``: ``fork`` is fastest; inside a process that
    already runs threads (a server) use ``cores = 1`` or ``forkserver`` (whose workers import
    PyMC anew on every update: about 11 s more per update on a 2-core machine)."""
    target_accept: float = 0.8
    sampler: Sampler = "nutpie"
    """Which NUTS runs the model: ``nutpie`` (fast) or ``pymc`` (PyMC's own, as the paper's)."""
    seed: int = 0
    """Base seed; each update's seed also depends on the buffer's length, so the belief after a
    given buffer does not depend on what was inferred before."""

    def __post_init__(self) -> None:
        for name in ("chains", "draws", "cores"):
            if getattr(self, name) < 1:
                raise ValueError(f"MCMCConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.tune < 0:
            raise ValueError(f"MCMCConfig.tune must be >= 0, got {self.tune}")
        if not 0.0 < self.target_accept < 1.0:
            raise ValueError(f"MCMCConfig.target_accept must be in (0, 1), got {self.target_accept}")
        if self.sampler not in ("nutpie", "pymc"):
            raise ValueError(f"MCMCConfig.sampler must be nutpie or pymc, got {self.sampler!r}")
        if self.start_method not in ("fork", "forkserver", "spawn"):
            raise ValueError(f"MCMCConfig.start_method must be fork, forkserver or spawn, got {self.start_method!r}")


def rao_blackwell(pi_draws: np.ndarray, log_likelihood: np.ndarray) -> np.ndarray:
    """``P(c | y)`` (4,) from draws of the concept weights ``pi_draws`` (n, 4) and the window's
    log-likelihoods ``log_likelihood`` (4,): mean over draws of ``p(c | pi, y)``."""
    with np.errstate(divide="ignore"):  # a weight that underflowed to 0 has log weight -inf
        log_w = np.log(pi_draws) + log_likelihood[None, :]
    log_w -= np.max(log_w, axis=1, keepdims=True)
    w = np.exp(log_w)
    probs = np.mean(w / np.sum(w, axis=1, keepdims=True), axis=0)
    return np.asarray(probs / probs.sum())


class MCMCInference:
    """The shared model's posterior by NUTS over the concept weights (a :class:`ConceptInference`).

    The PyMC model is built on the first update and reused; nutpie compiles it once, and PyMC's
    own NUTS step is built only when ``sampler="pymc"`` (30-45 s the first time PyTensor
    compiles it on a machine, then cached on disk).
    """

    def __init__(
        self, model: DynamicsModel, config: InferenceConfig | None = None, mcmc_config: MCMCConfig | None = None
    ) -> None:
        if not model.uses_concepts:
            raise ValueError("concept inference needs a model whose predictions depend on the concept")
        self.model = model
        self.config = config if config is not None else InferenceConfig()
        self.mcmc_config = mcmc_config if mcmc_config is not None else MCMCConfig()
        self._obs_std = self.config.observation_std()
        self._model: Any = None  # the pm.Model, built on first use
        self._step: Any = None  # PyMC's NUTS step (sampler "pymc" only), built on first use
        self._compiled: Any = None  # nutpie's compiled model, built on first use

    def _build(self) -> Any:
        import pymc as pm  # noqa: PLC0415 - PyMC takes seconds to import; only this engine needs it
        import pytensor.tensor as pt  # noqa: PLC0415 - as above

        with pm.Model() as pymc_model:
            log_lik = pm.Data("log_likelihood", np.zeros(N_CONCEPTS))
            pi = pm.Dirichlet("pi", a=np.full(N_CONCEPTS, self.config.concentration / N_CONCEPTS))
            pm.Potential("observations", pm.math.logsumexp(pt.log(pi) + log_lik))
        return pymc_model

    def sample_weights(self, log_likelihood: np.ndarray, seed: int) -> np.ndarray:
        """Posterior draws of the concept weights ``pi`` (chains * draws, 4) given ``L_c`` (4,)."""
        import pymc as pm  # noqa: PLC0415 - see _build

        log_likelihood = np.asarray(log_likelihood, dtype=float).reshape(N_CONCEPTS)
        if not np.isfinite(log_likelihood).all():
            raise ValueError(f"log-likelihoods must be finite, got {log_likelihood.tolist()}")
        if self._model is None:
            self._model = self._build()
        pymc_model = self._model
        cfg = self.mcmc_config
        # Only differences between concepts matter: shift so the largest is 0.
        shifted = log_likelihood - log_likelihood.max()
        if cfg.sampler == "nutpie":
            return self._sample_nutpie(pymc_model, shifted, seed)
        if self._step is None:  # PyMC's NUTS compiles its own functions: only when it samples
            with pymc_model:
                self._step = pm.NUTS(target_accept=cfg.target_accept)
        step = self._step
        pm.set_data({"log_likelihood": shifted}, model=pymc_model)
        trace = pm.sample(
            draws=cfg.draws,
            tune=cfg.tune,
            chains=cfg.chains,
            cores=min(cfg.cores, cfg.chains),
            step=step,
            random_seed=seed,
            model=pymc_model,
            mp_ctx=cfg.start_method,
            progressbar=False,
            quiet=True,
            compute_convergence_checks=False,
            return_inferencedata=False,
        )
        return np.asarray(trace.get_values("pi", combine=True), dtype=float).reshape(-1, N_CONCEPTS)

    def _sample_nutpie(self, pymc_model: Any, shifted: np.ndarray, seed: int) -> np.ndarray:
        import nutpie  # noqa: PLC0415 - see _build

        if self._compiled is None:
            self._compiled = nutpie.compile_pymc_model(pymc_model)
        cfg = self.mcmc_config
        trace = nutpie.sample(
            self._compiled.with_data(log_likelihood=shifted),
            draws=cfg.draws,
            tune=cfg.tune,
            chains=cfg.chains,
            cores=min(cfg.cores, cfg.chains),
            seed=seed,
            target_accept=cfg.target_accept,
            progress_bar=False,
        )
        return np.asarray(trace.posterior["pi"].values, dtype=float).reshape(-1, N_CONCEPTS)

    def posterior(self, buffer: PushBuffer) -> Belief:
        """``P(c | last window of the buffer)`` (4,) by NUTS, and the current state's estimate."""
        if len(buffer) == 0:
            return Belief.uniform(buffer.last_state, self._obs_std)
        evidence = concept_evidence(self.model, buffer, self.config)
        seed = int(np.random.SeedSequence([self.mcmc_config.seed, len(buffer)]).generate_state(1)[0])
        probs = rao_blackwell(self.sample_weights(evidence.log_likelihood, seed), evidence.log_likelihood)
        mean, std = fuse_state(evidence, probs, buffer.last_state, self._obs_std)
        return Belief(probs, mean, std)
