"""The paper's analysis figures of one trained HMA model: Fig. 3 (the concepts as clusters),
Fig. 4 (A: predicted forces against the friction cone; B: resistance against height) and
Fig. 5 (the belief over a stuck and an easy push, seen through noisy sensors).

``jenga figures`` draws them for a model and its exploration data; an evaluation draws them
for its best-trained HMA cell and lists them on its run page. A figure the data cannot give
(say, 12 samples with no contact in them, or a tower with no stuck block) is left out and
the reason kept, rather than failing the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.concepts.plot import plot_concepts
from jenga_core.game.movability import example_pushes
from jenga_core.inference.belief import InferenceConfig, noisy_buffer
from jenga_core.inference.exact import ExactInference
from jenga_core.inference.plot import belief_trace, plot_belief_evolution
from jenga_core.models.hma import HMAModel
from jenga_core.models.physics_checks import (
    FrictionConeFigures,
    ResistanceFigures,
    plot_friction_cone,
    plot_resistance_height,
)
from jenga_core.models.transitions import TransitionSet

FIGURE_FILES = {
    "fig3": "fig3_concepts.png",
    "fig4a": "fig4a_friction_cone.png",
    "fig4b": "fig4b_resistance_height.png",
    "fig5": "fig5_beliefs.png",
}
"""Each figure's name and its file in the output folder."""


@dataclass(frozen=True)
class AnalysisFigures:
    """What :func:`analysis_figures` drew: ``files`` maps a figure name (``FIGURE_FILES``) to
    its PNG; ``skipped`` maps a figure left out to why; the figures' numbers alongside
    (``final_beliefs``: push name -> concept label -> probability at the push's end)."""

    folder: Path
    files: dict[str, Path] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    friction_cone: FrictionConeFigures | None = None
    resistance_height: ResistanceFigures | None = None
    final_beliefs: dict[str, dict[str, float]] = field(default_factory=dict)


def analysis_figures(model: HMAModel, data: TransitionSet, folder: Path, tower_seed: int) -> AnalysisFigures:
    """Draw Figs. 3 to 5 of ``model`` into ``folder`` (created).

    ``data`` are transitions the model learned from (or any exploration data), labelled here by
    the model's concepts; Fig. 5 takes a stuck and an easy push of the tower of ``tower_seed``
    (straight pushes from its rest state), observed with the inference's sensor noise (rng
    seeded by ``tower_seed``).
    """
    if len(data) == 0:
        raise ValueError("analysis figures need at least one transition")
    folder.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    final: dict[str, dict[str, float]] = {}
    path = {name: folder / file for name, file in FIGURE_FILES.items()}
    features = data.features()
    labelled = data.with_concepts(model.concepts.classify(features))
    files["fig3"] = plot_concepts(model.concepts, features, path["fig3"])
    cone = resistance = None
    try:
        cone = plot_friction_cone(model.dynamics, labelled, path["fig4a"])
        files["fig4a"] = path["fig4a"]
        resistance = plot_resistance_height(model.dynamics, labelled, path["fig4b"])
        files["fig4b"] = path["fig4b"]
    except ValueError as exc:
        skipped.update({name: str(exc) for name in ("fig4a", "fig4b") if name not in files})
    try:
        stuck, easy = example_pushes(tower_seed)
    except ValueError as exc:
        skipped["fig5"] = str(exc)
    else:
        config = InferenceConfig()
        rng = np.random.default_rng(tower_seed)
        buffers = {
            name: noisy_buffer(TransitionSet.from_pushes([record]), config.observation_std(), rng)
            for name, record in (("stuck block", stuck), ("easy block", easy))
        }
        engine = ExactInference(model.dynamics, config)
        files["fig5"] = plot_belief_evolution(buffers, engine, model.dynamics, path["fig5"])
        for name, buffer in buffers.items():
            p = belief_trace(engine, buffer)[-1]
            final[name] = {c.label: float(p[int(c)]) for c in Concept}
    return AnalysisFigures(folder, files, skipped, cone, resistance, final)
