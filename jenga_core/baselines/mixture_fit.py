"""Fitting one output's mixture of regressions (see :mod:`jenga_core.baselines.mixture`): EM, and
the number of components chosen by cross-validation.

EM: the E-step computes responsibilities; the M-step solves a weighted ridge regression and a
weighted variance per expert (floored at ``min_sigma``), and takes ``gate_steps`` Newton steps
under Boehning's bound on the multinomial logistic gating (a fixed curvature, so each step
raises the gating's penalised likelihood: a generalised EM). EM stops when the log likelihood
per row gains less than ``tolerance``. Initialisation (seeded): components from the quantiles
of one linear fit's residuals, and for ``restarts > 1`` also from random linear partitions of
the input; the restart with the highest training likelihood is kept. The five folds (and the
restarts) are fitted together as one batch of weighted fits (a fold's held-out rows weigh 0).
About 4 s (one core) for 1,000 real samples and 18 s for 5,250.

Cross-validation holds out whole pushes (samples of one push are strongly correlated; holding
out rows would reward memorising pushes), and picks the smallest ``H`` whose mean held-out log
likelihood per row is within one standard error (over folds) of the best (the one-standard-error
rule; ``one_standard_error=False`` takes the maximum). Gating weights under ``min_weight`` are
dropped in the held-out scores, as in prediction.

Everything here is in standardised units, on the design ``[x, 1]`` (n, 13) the model builds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import softmax
from sklearn.model_selection import KFold

_MIN_FOLDS = 2
"""Fewest folds of the cross-validation that picks the components (one to fit, one held out)."""


@dataclass(frozen=True)
class MixtureConfig:
    """How a :class:`~jenga_core.baselines.mixture.MixtureOfRegressions` is built and fitted
    (standardised units throughout)."""

    components: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    """Candidate numbers of components, per output; cross-validation picks one."""
    folds: int = 5
    """Cross-validation folds (over pushes; over rows if the data has fewer pushes than folds)."""
    patience: int = 2
    """Candidates are tried in increasing order; the search stops once this many in a row have not
    beaten the best held-out score (0: try them all)."""
    one_standard_error: bool = True
    """Pick the smallest candidate within one standard error of the best held-out likelihood
    (else the best)."""
    max_iterations: int = 100
    """EM iterations at most, per fit."""
    tolerance: float = 1e-3
    """EM stops when the penalised log likelihood per row rises by less than this (nats)."""
    gate_steps: int = 2
    """Boehning-bound Newton steps on the gating per M-step."""
    restarts: int = 1
    """EM starts per fit: residual quantiles, then random linear partitions of the input (on the
    first 1,000 real samples a second start, with a 10x tighter tolerance, cost 2.7x the time and
    predicted no better on the last 1,000)."""
    ridge: float = 1e-2
    """L2 penalty on each expert's coefficients (added to its weighted Gram matrix)."""
    gate_ridge: float = 1e-2
    """L2 penalty on the gating coefficients."""
    min_sigma: float = 1e-3
    """Floor of an expert's noise standard deviation (standardised output units): an expert on
    rows that never change would otherwise collapse to zero variance."""
    min_weight: float = 0.005
    """Gating weights below this are dropped (the rest renormalised) when predicting, sampling and
    scoring held-out rows: a component with a weight of 1e-3 whose mean lies far from the others
    (a near-deterministic output, a linear expert extrapolated off its region) otherwise decides
    the moment-matched std while hardly ever being drawn. With the stratified draws of
    :meth:`~jenga_core.baselines.mixture.MixtureOfRegressions.sample` every kept component appears
    at least once in 400 draws. On the real data (first 1,000 samples) 0.005 predicted as well as
    no pruning; without it the draws' spread disagreed with the std by up to 100x in
    :func:`~jenga_core.testing.check_dynamics_model`."""
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.components or min(self.components) < 1:
            raise ValueError(f"MixtureConfig.components must be positive counts, got {self.components}")
        if self.folds < _MIN_FOLDS:
            raise ValueError(f"MixtureConfig.folds must be >= {_MIN_FOLDS}, got {self.folds}")
        if self.restarts < 1 or self.max_iterations < 1 or self.gate_steps < 1:
            raise ValueError("MixtureConfig.restarts, max_iterations and gate_steps must be >= 1")
        if self.patience < 0:
            raise ValueError(f"MixtureConfig.patience must be >= 0, got {self.patience}")
        if self.min_sigma <= 0 or self.ridge <= 0 or self.gate_ridge <= 0:
            raise ValueError("MixtureConfig.min_sigma, ridge and gate_ridge must be positive")
        if not 0.0 <= self.min_weight * max(self.components) < 1.0:
            raise ValueError(f"MixtureConfig.min_weight must be in [0, 1 / max(components)), got {self.min_weight}")


@dataclass(frozen=True)
class Mixture:
    """One output's mixture of H experts on the design ``[x, 1]`` (n, 13): ``gate`` (13, H) softmax
    gating coefficients (column 0 is the reference, zero), ``coef`` (13, H) the experts' linear
    coefficients, ``sigma`` (H,) their noise standard deviations (standardised units)."""

    gate: np.ndarray
    coef: np.ndarray
    sigma: np.ndarray

    @property
    def components(self) -> int:
        return int(self.sigma.shape[0])

    def parts(self, design: np.ndarray, min_weight: float) -> tuple[np.ndarray, np.ndarray]:
        """Gating weights (n, H), those below ``min_weight`` dropped and the rest renormalised, and
        expert means (n, H), for ``design`` (n, 13)."""
        return _pruned(softmax(design @ self.gate, axis=-1), min_weight), design @ self.coef

    def log_likelihood(self, design: np.ndarray, y: np.ndarray, min_weight: float) -> np.ndarray:
        """Log density of ``y`` (n,) per row under the pruned mixture of :meth:`parts`, (n,)."""
        pi, mu = self.parts(design, min_weight)
        with np.errstate(divide="ignore"):
            log_pi = np.log(pi)
        r = (y[:, None] - mu) / self.sigma
        return _logsumexp(log_pi - 0.5 * r * r - np.log(self.sigma) - 0.5 * np.log(2.0 * np.pi))


def _logsumexp(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """Log-sum-exp over ``axis`` of ``a`` (that axis dropped). Not ``scipy.special.logsumexp``:
    SciPy's sums apart from the largest term (``log1p``), which differs in the last bits, and
    the mixture's fits, so its cells, would change with it (jenga_core/DECISIONS.md)."""
    top = a.max(axis=axis, keepdims=True)
    return np.asarray(np.squeeze(top, axis) + np.log(np.sum(np.exp(a - top), axis=axis)))


def _pruned(pi: np.ndarray, min_weight: float) -> np.ndarray:
    """Gating weights (n, H) with those below ``min_weight`` set to zero, rows renormalised (the
    largest weight is at least 1/H, so a row never empties for ``min_weight`` < 1/H)."""
    kept = np.where(pi >= min_weight, pi, 0.0)
    return np.asarray(kept / kept.sum(axis=1, keepdims=True))


def push_folds(push: np.ndarray, folds: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train rows, held-out rows) per fold: whole pushes held out (rows if there are fewer
    pushes than folds); no folds when there are fewer rows than twice the folds."""
    n = len(push)
    if n < 2 * folds:
        return []
    splitter = KFold(n_splits=folds, shuffle=True, random_state=seed)
    pushes = np.unique(push)
    if len(pushes) < folds:
        return [(np.asarray(a), np.asarray(b)) for a, b in splitter.split(np.zeros(n))]
    out = []
    for _, held in splitter.split(pushes):
        mask = np.isin(push, pushes[held])
        out.append((np.flatnonzero(~mask), np.flatnonzero(mask)))
    return out


def choose_components(
    cfg: MixtureConfig,
    design: np.ndarray,
    y: np.ndarray,
    folds: list[tuple[np.ndarray, np.ndarray]],
    rng: np.random.Generator,
) -> tuple[int, np.ndarray]:
    """The number of components for one output, and each candidate's mean held-out log
    likelihood per row (len(components),)."""
    candidates = sorted(set(cfg.components))
    scores = np.full(len(cfg.components), np.nan)
    if not folds or len(candidates) == 1:
        return candidates[0], scores
    stats = Statistics.of(design, y)
    masks = np.zeros((len(folds), len(y)))
    for f, (train, _) in enumerate(folds):
        masks[f, train] = 1.0
    sizes = np.array([len(held) for _, held in folds], dtype=float)
    mean = np.full(len(candidates), -np.inf)
    se = np.zeros(len(candidates))
    for c, h in enumerate(candidates):
        best = int(np.argmax(mean))
        if cfg.patience and c - best > cfg.patience:
            break
        mixtures = fit_em(cfg, stats, masks, h, rng)
        per_fold = np.array(
            [
                float(np.mean(m.log_likelihood(design[held], y[held], cfg.min_weight)))
                for m, (_, held) in zip(mixtures, folds, strict=True)
            ]
        )
        # Folds of whole pushes hold out different numbers of rows: weight them by their rows.
        mean[c] = per_fold @ sizes / sizes.sum()
        se[c] = np.sqrt(np.sum(sizes * (per_fold - mean[c]) ** 2) / sizes.sum() / len(folds))
        scores[cfg.components.index(h)] = mean[c]
    best = int(np.argmax(mean))
    chosen = best
    if cfg.one_standard_error:
        chosen = next(c for c in range(len(candidates)) if mean[c] >= mean[best] - se[best])
    return candidates[chosen], scores


@dataclass(frozen=True)
class Statistics:
    """Per-row sufficient statistics of weighted least squares on ``design`` (n, d), ``y`` (n,):
    ``rows`` (n, d(d+1)/2 + d + 1) the upper triangle of ``x x^T``, then ``x y``, then ``y^2``,
    so that every expert's Gram matrix, right-hand side and residual sum of squares is one
    product ``resp^T rows``."""

    design: np.ndarray
    y: np.ndarray
    rows: np.ndarray
    upper: tuple[np.ndarray, np.ndarray]

    @classmethod
    def of(cls, design: np.ndarray, y: np.ndarray) -> Statistics:
        iu = np.triu_indices(design.shape[1])
        rows = np.concatenate([design[:, iu[0]] * design[:, iu[1]], design * y[:, None], (y * y)[:, None]], axis=1)
        return cls(design=design, y=y, rows=rows, upper=(iu[0], iu[1]))

    def grams(self, upper_moments: np.ndarray) -> np.ndarray:
        """Symmetric (..., d, d) matrices from their upper triangles (..., d(d+1)/2)."""
        d = self.design.shape[1]
        out = np.zeros((*upper_moments.shape[:-1], d, d))
        out[..., self.upper[0], self.upper[1]] = upper_moments
        out[..., self.upper[1], self.upper[0]] = upper_moments
        return out


def fit_em(
    cfg: MixtureConfig, stats: Statistics, weights: np.ndarray, h: int, rng: np.random.Generator
) -> list[Mixture]:
    """EM with ``h`` components for each of B weightings of the rows at once (``weights`` (B, n):
    a cross-validation fold is 1 on its training rows, 0 on its held-out rows); each the best of
    ``cfg.restarts`` starts by penalised training likelihood. Returns B mixtures.

    Arrays are laid out (fit, component, row) so that sums over components run over whole rows."""
    design, y = stats.design, stats.y
    n_fits = len(weights)
    restarts = cfg.restarts if h > 1 else 1
    w = np.repeat(weights, restarts, axis=0)[:, None, :]  # (E, 1, n), fit-major then restart
    resp = np.stack(
        [
            _initial_responsibilities(stats, wb, h, start=r, rng=rng, ridge=cfg.ridge)
            for wb in weights
            for r in range(restarts)
        ]
    )
    n_upper = len(stats.upper[0])
    # Boehning's bound on the gating's Hessian uses each weighting's X^T W X.
    gram_eig = np.linalg.eigh(stats.grams(w[:, 0, :] @ stats.rows[:, :n_upper]))
    gate = np.zeros((len(w), h, design.shape[1]))
    gate, coef, sigma = _m_step(cfg, stats, resp * w, w, gate=gate, gram_eig=gram_eig)
    total = w.sum(axis=(1, 2))
    objective = np.full(len(w), -np.inf)
    design_t = np.ascontiguousarray(design.T)
    for _ in range(cfg.max_iterations):
        logits = _batched(gate, design_t)  # (E, h, n)
        r = (y - _batched(coef, design_t)) / sigma[:, :, None]
        log_joint = logits - 0.5 * r * r - (np.log(sigma)[:, :, None] + 0.5 * np.log(2.0 * np.pi))
        lse_joint = _logsumexp(log_joint, axis=1)
        ll = lse_joint - _logsumexp(logits, axis=1)  # (E, n)
        log_joint -= lse_joint[:, None, :]
        new = (np.sum(w[:, 0, :] * ll, axis=1) - 0.5 * cfg.gate_ridge * np.sum(gate**2, axis=(1, 2))) / total
        done = bool(np.all(new - objective < cfg.tolerance))
        objective = np.maximum(objective, new)
        if done:
            break
        resp = np.exp(log_joint)
        gate, coef, sigma = _m_step(cfg, stats, resp * w, w, gate=gate, gram_eig=gram_eig)
    best = np.argmax(objective.reshape(n_fits, restarts), axis=1) + restarts * np.arange(n_fits)
    return [Mixture(gate=gate[e].T.copy(), coef=coef[e].T.copy(), sigma=sigma[e].copy()) for e in best]


def _batched(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for ``a`` (E, k, n) and ``b`` (n, m) as one 2-D product (twice as fast as the
    broadcast one), (E, k, m)."""
    e, k, n = a.shape
    return np.asarray((np.ascontiguousarray(a).reshape(e * k, n) @ b).reshape(e, k, b.shape[1]))


def _initial_responsibilities(
    stats: Statistics, w: np.ndarray, h: int, *, start: int, rng: np.random.Generator, ridge: float
) -> np.ndarray:
    """Soft starting responsibilities (h, n) for the rows weighted ``w`` (n,): start 0 bins the
    rows by the quantile of their residual under one weighted ridge regression; later starts cut
    the input space by a random linear softmax."""
    design, y = stats.design, stats.y
    n = len(y)
    if h == 1:
        return np.ones((1, n))
    if start == 0:
        wd = design * w[:, None]
        coef = np.linalg.solve(wd.T @ design + ridge * np.eye(design.shape[1]), wd.T @ y)
        residual = y - design @ coef
        rank = np.argsort(np.argsort(residual, kind="stable"), kind="stable")
        label = np.minimum(rank * h // n, h - 1)
    else:
        label = np.argmax(design @ rng.normal(0.0, 2.0, (design.shape[1], h)), axis=1)
    resp = np.full((h, n), 0.1 / h)
    resp[label, np.arange(n)] += 0.9
    return resp


def _m_step(
    cfg: MixtureConfig,
    stats: Statistics,
    resp: np.ndarray,
    w: np.ndarray,
    *,
    gate: np.ndarray,
    gram_eig: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One M-step for E fits at once: ``resp`` (E, h, n) responsibilities times row weights,
    ``w`` (E, 1, n) the row weights, ``gate`` (E, h, d) the current gating. Experts by weighted
    ridge regression and weighted variance; the gating by ``gate_steps`` Newton steps under
    Boehning's bound. Returns gate (E, h, d), coef (E, h, d), sigma (E, h)."""
    design = stats.design
    d = design.shape[1]
    h = resp.shape[1]
    moments = _batched(resp, stats.rows)  # (E, h, m)
    n_upper = len(stats.upper[0])
    grams = stats.grams(moments[..., :n_upper])
    rhs = moments[..., n_upper : n_upper + d]
    coef = np.linalg.solve(grams + cfg.ridge * np.eye(d), rhs[..., None])[..., 0]  # (E, h, d)
    # sum_n r_nk (y_n - x_n^T b_k)^2 = sum r y^2 - 2 b^T X^T R y + b^T X^T R X b, from the moments.
    quad = np.einsum("ekd,ekdf,ekf->ek", coef, grams, coef)
    sq = np.maximum(moments[..., -1] - 2.0 * np.sum(coef * rhs, axis=-1) + quad, 0.0)
    mass = resp.sum(axis=2)
    sigma = np.sqrt(np.maximum(sq / np.maximum(mass, 1e-12), cfg.min_sigma**2))
    gate = gate.copy()
    if h > 1:
        b, v = gram_eig  # (E, d), (E, d, d)
        # Boehning: the Hessian of the multinomial log likelihood (reference class 0 fixed) is
        # bounded by A (x) X^T W X with A = (I - 11^T / h) / 2 over the h - 1 free classes.
        a, u = np.linalg.eigh(0.5 * (np.eye(h - 1) - 1.0 / h))
        denom = a[None, :, None] * b[:, None, :] + cfg.gate_ridge  # (E, h - 1, d)
        design_t = design.T
        for _ in range(cfg.gate_steps):
            logits = _batched(gate, design_t)
            pi = softmax(logits, axis=1)
            grad = _batched(resp[:, 1:] - w * pi[:, 1:], design) - cfg.gate_ridge * gate[:, 1:]  # (E, h - 1, d)
            gate[:, 1:] += u @ (((u.T @ grad @ v) / denom) @ np.swapaxes(v, 1, 2))
    return gate, coef, sigma
