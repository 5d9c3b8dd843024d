"""Consistency of the concepts: the mixture refitted on fresh random draws of samples.

The paper repeated the draw of 80 samples and the variational fit 10 times and checked that
the same clusters came back. :func:`check_consistency` does that and reports how often each
concept (and all four together) was found and how much each concept's mean moves between
repeats; :func:`learn_concepts` uses the first repeat that found all four.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jenga_core.concepts.clustering import ConceptConfig, ConceptSet, fit_concepts
from jenga_core.concepts.concept import Concept
from jenga_core.concepts.features import feature_index
from jenga_core.sim.tower import RADIUS_OF_GYRATION


@dataclass(frozen=True)
class ConceptSummary:
    """One concept over the repeats: in how many it was found, and the mean and spread
    (standard deviation over repeats) of its mean motion per sample (m), force (N),
    rotation (rad) and depth along the push (m)."""

    concept: str
    found: int
    motion_mean: float
    motion_sd: float
    force_mean: float
    force_sd: float
    rotation_mean: float
    rotation_sd: float
    depth_mean: float
    depth_sd: float


@dataclass(frozen=True)
class ConsistencyReport:
    repeats: int
    complete: int
    """Repeats that found all four concepts."""
    clusters_kept: tuple[int, ...]
    """Clusters kept in each repeat."""
    concepts: tuple[ConceptSummary, ...]


def _describe(concept_sets: list[ConceptSet], concept: Concept) -> ConceptSummary:
    means = [cs.concept_mean(concept) for cs in concept_sets if concept in cs.concepts]
    if not means:
        nan = float("nan")
        return ConceptSummary(concept.label, 0, nan, nan, nan, nan, nan, nan, nan, nan)
    m = np.array(means)
    motion = m[:, feature_index("dq_x")]
    force = np.hypot(m[:, feature_index("f_x")], m[:, feature_index("f_y")])
    rotation = m[:, feature_index("q_theta")] / RADIUS_OF_GYRATION
    depth = m[:, feature_index("q_x")]
    return ConceptSummary(
        concept.label,
        len(means),
        float(motion.mean()),
        float(motion.std()),
        float(force.mean()),
        float(force.std()),
        float(rotation.mean()),
        float(rotation.std()),
        float(depth.mean()),
        float(depth.std()),
    )


def repeat_fits(
    features: np.ndarray, push: np.ndarray, seed: int, repeats: int, config: ConceptConfig | None = None
) -> list[ConceptSet]:
    """``repeats`` fits on fresh draws (seeds ``seed``, ``seed + 1``, ...); arguments as
    :func:`~jenga_core.concepts.clustering.fit_concepts`."""
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    return [fit_concepts(features, push, seed + k, config) for k in range(repeats)]


def summarize_fits(concept_sets: list[ConceptSet]) -> ConsistencyReport:
    return ConsistencyReport(
        repeats=len(concept_sets),
        complete=sum(cs.complete for cs in concept_sets),
        clusters_kept=tuple(len(cs.clusters) for cs in concept_sets),
        concepts=tuple(_describe(concept_sets, c) for c in Concept),
    )


def check_consistency(
    features: np.ndarray, push: np.ndarray, seed: int = 0, repeats: int = 10, config: ConceptConfig | None = None
) -> ConsistencyReport:
    """Refit ``repeats`` times on fresh draws and summarise what came back."""
    return summarize_fits(repeat_fits(features, push, seed, repeats, config))


def learn_concepts(
    features: np.ndarray, push: np.ndarray, seed: int = 0, repeats: int = 10, config: ConceptConfig | None = None
) -> tuple[ConceptSet, ConsistencyReport]:
    """The concepts of the samples: the first of ``repeats`` fits that found all four
    concepts (else the one that found the most), and the consistency report of all of them."""
    fits = repeat_fits(features, push, seed, repeats, config)
    _, chosen = max(enumerate(fits), key=lambda kv: (len(kv[1].concepts), -kv[0]))
    return chosen, summarize_fits(fits)
