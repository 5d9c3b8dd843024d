"""Concepts from exploration: a Dirichlet-process Gaussian mixture over push samples.

As the paper (Materials and Methods, "Concepts Learning via Clustering"): 80 random push
samples, scikit-learn's variational mixture with a Dirichlet-process prior (concentration
0.7) and at most 30 iterations; the clusters whose posterior weight is meaningful are kept
and named from their means (:mod:`jenga_core.concepts.naming`). Clusters given the same name
together make that concept. A :class:`ConceptSet` labels any transition with its concept and
is saved as JSON (no pickle).

The 80 samples are drawn push by push: a random push, then a random sample of it. Drawn
uniformly over samples instead, the long pushes of loose blocks (35 samples each) would
drown the short pushes of stuck ones (6 samples), and with them the "no move" behaviour.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import BayesianGaussianMixture

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.concepts.features import FEATURE_DIM, FEATURE_FIELDS, FeatureScale
from jenga_core.concepts.naming import NamingConfig, name_cluster
from jenga_core.files import write_text
from jenga_core.primitives.records import BATCH_NDIM

FORMAT_VERSION = 1
MIN_CONCEPT_SAMPLES = 2
"""Fewest samples concepts are learnt from (scikit-learn's mixture fits no fewer), a count."""
USED_WEIGHT = 1e-3
"""Posterior weight (a fraction) from which a mixture component counts as used (``n_components_used``)."""


@dataclass(frozen=True)
class ConceptConfig:
    """How concepts are learned (the paper's values by default)."""

    n_samples: int = 80
    concentration: float = 0.7
    """Dirichlet-process concentration (``weight_concentration_prior``)."""
    max_iterations: int = 30
    max_clusters: int = 10
    """Truncation of the Dirichlet process: most clusters the mixture can use."""
    covariance: Literal["full", "diag"] = "diag"
    """Per-cluster covariance. With 80 samples a full 17 x 17 covariance (153 numbers a
    cluster) splits one behaviour into several clusters; diagonal ones keep them whole."""
    min_weight: float = 0.03
    """A cluster is kept when its posterior weight is at least this (2.4 of 80 samples)."""
    reg_covar: float = 1e-4
    """Added to covariances (in scaled feature units), against singular clusters."""
    draw: Literal["per_push", "uniform"] = "per_push"
    """How the samples are drawn: a random sample of a random push, or uniformly."""
    scale: FeatureScale = field(default_factory=FeatureScale)
    naming: NamingConfig = field(default_factory=NamingConfig)

    def __post_init__(self) -> None:
        if self.n_samples < MIN_CONCEPT_SAMPLES:
            raise ValueError(f"ConceptConfig.n_samples must be >= {MIN_CONCEPT_SAMPLES}, got {self.n_samples}")
        if self.max_clusters < 1 or self.max_iterations < 1:
            raise ValueError("ConceptConfig.max_clusters and max_iterations must be >= 1")
        if not 0.0 <= self.min_weight < 1.0:
            raise ValueError(f"ConceptConfig.min_weight must be in [0, 1), got {self.min_weight}")


@dataclass(frozen=True)
class Cluster:
    """One kept mixture component, SI feature units: ``mean`` (17,), ``variance`` (17,) (the
    diagonal of its covariance; the full matrix when fitted with full covariance is
    ``covariance`` (17, 17)), its posterior ``weight`` and the concept it was named."""

    concept: Concept
    weight: float
    mean: np.ndarray
    covariance: np.ndarray

    @property
    def variance(self) -> np.ndarray:
        return np.diag(self.covariance)


@dataclass(frozen=True)
class ConceptSet:
    """Learned concepts: the kept clusters, each named; labels transitions by concept."""

    clusters: tuple[Cluster, ...]
    scale: FeatureScale
    config: ConceptConfig
    seed: int
    n_components_used: int
    """Components of the mixture with any weight (>= :data:`USED_WEIGHT`) before the meaningful ones were kept."""

    @property
    def concepts(self) -> frozenset[Concept]:
        """The concepts found (one or more clusters each)."""
        return frozenset(c.concept for c in self.clusters)

    @property
    def complete(self) -> bool:
        """Whether all four concepts were found."""
        return len(self.concepts) == N_CONCEPTS

    def concept_mean(self, concept: Concept) -> np.ndarray:
        """The weighted mean feature vector (17,) of a concept's clusters, SI units."""
        members = [c for c in self.clusters if c.concept == concept]
        if not members:
            raise KeyError(f"concept {concept.label!r} was not found")
        w = np.array([c.weight for c in members])
        return np.asarray(np.average([c.mean for c in members], axis=0, weights=w))

    def log_responsibilities(self, features: np.ndarray) -> np.ndarray:
        """Log posterior of each kept cluster for each row of ``features`` (n, 17), (n, k)."""
        x = np.atleast_2d(features) / self.scale.vector()
        out = np.empty((len(x), len(self.clusters)))
        s2 = self.scale.vector() ** 2
        for k, c in enumerate(self.clusters):
            mean = c.mean / self.scale.vector()
            cov = c.covariance / np.sqrt(np.outer(s2, s2))
            _sign, logdet = np.linalg.slogdet(cov)
            r = x - mean
            maha = np.einsum("ni,ni->n", r, np.linalg.solve(cov, r.T).T)
            out[:, k] = np.log(c.weight) - 0.5 * (maha + logdet + FEATURE_DIM * np.log(2 * np.pi))
        return out - np.logaddexp.reduce(out, axis=1, keepdims=True)

    def concept_probabilities(self, features: np.ndarray) -> np.ndarray:
        """P(concept | features) for each row, (n, 4) in Concept order (0 for concepts not found)."""
        resp = np.exp(self.log_responsibilities(features))
        probs = np.zeros((len(resp), N_CONCEPTS))
        for k, c in enumerate(self.clusters):
            probs[:, int(c.concept)] += resp[:, k]
        return probs

    def classify(self, features: np.ndarray) -> np.ndarray:
        """The most probable concept code of each row of ``features`` (n, 17), (n,)."""
        return np.asarray(np.argmax(self.concept_probabilities(features), axis=1), dtype=np.int64)

    def to_json(self) -> dict[str, Any]:
        return {
            "format": "jenga-concepts",
            "version": FORMAT_VERSION,
            "feature_fields": list(FEATURE_FIELDS),
            "seed": self.seed,
            "n_components_used": self.n_components_used,
            "config": asdict(self.config),
            "clusters": [
                {
                    "concept": c.concept.name,
                    "weight": c.weight,
                    "mean": c.mean.tolist(),
                    "covariance": c.covariance.tolist(),
                }
                for c in self.clusters
            ],
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> ConceptSet:
        if doc.get("format") != "jenga-concepts":
            raise ValueError("not a concept set (format is not 'jenga-concepts')")
        if doc.get("version") != FORMAT_VERSION:
            raise ValueError(f"concept set version {doc.get('version')!r}, this code reads {FORMAT_VERSION}")
        if list(doc["feature_fields"]) != list(FEATURE_FIELDS):
            raise ValueError("concept set was made with other features")
        cfg = dict(doc["config"])
        scale = FeatureScale(**cfg.pop("scale"))
        naming = NamingConfig(**cfg.pop("naming"))
        config = ConceptConfig(**cfg, scale=scale, naming=naming)
        clusters = tuple(
            Cluster(
                concept=Concept[c["concept"]],
                weight=float(c["weight"]),
                mean=np.asarray(c["mean"], dtype=float).reshape(FEATURE_DIM),
                covariance=np.asarray(c["covariance"], dtype=float).reshape(FEATURE_DIM, FEATURE_DIM),
            )
            for c in doc["clusters"]
        )
        if not clusters:
            raise ValueError("concept set has no clusters")
        return cls(clusters, scale, config, int(doc["seed"]), int(doc["n_components_used"]))

    def save(self, path: Path) -> None:
        write_text(path, json.dumps(self.to_json(), indent=1))

    @classmethod
    def load(cls, path: Path) -> ConceptSet:
        try:
            doc = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot read concept set {path}: {exc}") from exc
        try:
            return cls.from_json(doc)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"corrupt concept set {path}: missing or wrong field {exc}") from exc


def draw_samples(push: np.ndarray, n: int, rng: np.random.Generator, how: str = "per_push") -> np.ndarray:
    """Indices of ``n`` of the samples whose push ids are ``push`` (m,): per push (a random
    push, then one of its samples, with replacement) or uniformly (without replacement)."""
    if len(push) < MIN_CONCEPT_SAMPLES:
        raise ValueError(f"need at least {MIN_CONCEPT_SAMPLES} samples to learn concepts, got {len(push)}")
    if how == "uniform":
        return np.asarray(rng.choice(len(push), size=min(n, len(push)), replace=False))
    if how != "per_push":
        raise ValueError(f"unknown draw {how!r}: use 'per_push' or 'uniform'")
    pushes, inverse = np.unique(push, return_inverse=True)
    members = [np.flatnonzero(inverse == k) for k in range(len(pushes))]
    chosen = rng.integers(len(pushes), size=n)
    return np.array([members[k][rng.integers(len(members[k]))] for k in chosen])


def fit_concepts(features: np.ndarray, push: np.ndarray, seed: int, config: ConceptConfig | None = None) -> ConceptSet:
    """Draw ``config.n_samples`` of the samples with ``seed``, fit the mixture, keep and name
    the meaningful clusters. ``features`` (m, 17) of every exploration sample
    (:func:`~jenga_core.concepts.features.concept_features`, SI units), ``push`` (m,) their
    push ids."""
    config = config or ConceptConfig()
    features = np.asarray(features, dtype=float)
    if features.ndim != BATCH_NDIM or features.shape[1] != FEATURE_DIM or len(push) != len(features):
        raise ValueError(f"features must be (m, {FEATURE_DIM}) with one push id a row, got {features.shape}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    idx = draw_samples(np.asarray(push), config.n_samples, rng, config.draw)
    features = features[idx]
    scale = config.scale.vector()
    mixture = BayesianGaussianMixture(
        n_components=min(config.max_clusters, len(idx)),
        covariance_type=config.covariance,
        weight_concentration_prior_type="dirichlet_process",
        weight_concentration_prior=config.concentration,
        max_iter=config.max_iterations,
        reg_covar=config.reg_covar,
        random_state=int(rng.integers(2**31 - 1)),
    )
    with warnings.catch_warnings():
        # 30 iterations is the paper's budget: sklearn warns it did not converge; expected.
        warnings.simplefilter("ignore", ConvergenceWarning)
        mixture.fit(features / scale)
    weights = np.asarray(mixture.weights_)
    clusters = []
    for k in np.flatnonzero(weights >= config.min_weight):
        mean = np.asarray(mixture.means_[k]) * scale
        if config.covariance == "diag":
            cov = np.diag(np.asarray(mixture.covariances_[k]) * scale**2)
        else:
            cov = np.asarray(mixture.covariances_[k]) * np.outer(scale, scale)
        clusters.append(Cluster(name_cluster(mean, config.naming), float(weights[k]), mean, cov))
    if not clusters:
        raise ValueError("the mixture kept no cluster: lower ConceptConfig.min_weight")
    total = sum(c.weight for c in clusters)
    clusters = [Cluster(c.concept, c.weight / total, c.mean, c.covariance) for c in clusters]
    clusters.sort(key=lambda c: (int(c.concept), -c.weight))
    return ConceptSet(tuple(clusters), config.scale, config, seed, int(np.sum(weights >= USED_WEIGHT)))
