"""The paper's Fig. 3: the learned clusters projected to normal force, block rotation and
extraction depth, with the samples they label, as a PNG (matplotlib, no display needed)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jenga_core.concepts.clustering import ConceptSet
from jenga_core.concepts.concept import Concept
from jenga_core.concepts.features import feature_index
from jenga_core.files import atomic_path
from jenga_core.sim.tower import RADIUS_OF_GYRATION

CONCEPT_COLOURS: Mapping[Concept, str] = MappingProxyType(
    {
        Concept.NO_BLOCK: "#2ca02c",
        Concept.NO_MOVE: "#7f7f7f",
        Concept.EASY_MOVE: "#1f77b4",
        Concept.HARD_MOVE: "#e6b400",
    }
)
"""The paper's colours: green no block, grey no move, blue easy move, yellow hard move."""

_AXES = (
    ("f_x", "normal force (N)", 1.0),
    ("q_theta", "block rotation (rad)", 1.0 / RADIUS_OF_GYRATION),
    ("q_x", "extraction depth (dm)", 10.0),
)


def _project(x: np.ndarray) -> np.ndarray:
    cols = [feature_index(name) for name, _, _ in _AXES]
    return x[..., cols] * np.array([k for _, _, k in _AXES])


def plot_concepts(concepts: ConceptSet, features: np.ndarray, path: Path, max_points: int = 2000) -> Path:
    """Write the figure to ``path`` (PNG): ``features`` (n, 17) SI units, e.g. the exploration
    samples, drawn as points coloured by their concept; each kept cluster as its 2-sigma
    ellipsoid (the projection of its covariance)."""
    labels = concepts.classify(features)
    rng = np.random.default_rng(0)
    shown = rng.permutation(len(features))[:max_points]
    fig = Figure(figsize=(7.5, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    pts = _project(features[shown])
    for concept in Concept:
        mask = labels[shown] == int(concept)
        if mask.any():
            ax.scatter(*pts[mask].T, s=4, alpha=0.25, color=CONCEPT_COLOURS[concept])
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)], axis=-1)
    cols = [feature_index(name) for name, _, _ in _AXES]
    k = np.array([k for _, _, k in _AXES])
    for cluster in concepts.clusters:
        centre = cluster.mean[cols] * k
        cov = cluster.covariance[np.ix_(cols, cols)] * np.outer(k, k)
        vals, vecs = np.linalg.eigh(cov)
        radii = 2.0 * np.sqrt(np.maximum(vals, 0.0))
        surf = centre + (sphere * radii) @ vecs.T
        ax.plot_wireframe(*np.moveaxis(surf, -1, 0), color=CONCEPT_COLOURS[cluster.concept], linewidth=0.6)
    for concept in Concept:
        if concept in concepts.concepts:
            ax.plot([], [], color=CONCEPT_COLOURS[concept], label=concept.label)
    ax.set_xlabel(_AXES[0][1])
    ax.set_ylabel(_AXES[1][1])
    ax.set_zlabel(_AXES[2][1])
    ax.set_title(f"Concepts from exploration ({len(concepts.clusters)} clusters kept)")
    ax.legend(loc="upper left")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    return path
