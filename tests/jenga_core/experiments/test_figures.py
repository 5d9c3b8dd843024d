"""Figs. 3 to 5 of a trained model: the shipped model on a small exploration draws every
figure with its numbers; data with no contact leaves Fig. 4 out with the reason."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from jenga_core.concepts.concept import Concept
from jenga_core.experiments.figures import FIGURE_FILES, analysis_figures
from jenga_core.game.exploration import ExplorationConfig, explore_tower
from jenga_core.models.hma import HMAModel
from jenga_core.models.transitions import TransitionSet

SHIPPED = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"


@pytest.fixture(scope="module")
def explored() -> TransitionSet:
    return TransitionSet.from_pushes(explore_tower(3, ExplorationConfig(max_pushes=6)).pushes)


def test_the_shipped_model_draws_figures_3_to_5(explored: TransitionSet, tmp_path: Path) -> None:
    model = HMAModel.load(SHIPPED)
    figures = analysis_figures(model, explored, tmp_path / "figs", tower_seed=1000)
    assert figures.skipped == {}
    assert set(figures.files) == set(FIGURE_FILES)
    for name, path in figures.files.items():
        image = cv2.imread(str(path))
        assert image is not None and image.shape[0] > 200 and image.std() > 5, name  # drawn, not blank
    assert figures.friction_cone is not None and 0.0 <= figures.friction_cone.inside <= 1.0
    beliefs = figures.final_beliefs
    assert set(beliefs) == {"stuck block", "easy block"}
    for p in beliefs.values():
        assert sum(p.values()) == pytest.approx(1.0)
    # the stuck push ends believed stuck more than the easy one does (the paper's Fig. 5)
    stuck = Concept.NO_MOVE.label
    assert beliefs["stuck block"][stuck] > beliefs["easy block"][stuck]


def test_data_without_contact_leaves_figure_4_out_with_the_reason(explored: TransitionSet, tmp_path: Path) -> None:
    model = HMAModel.load(SHIPPED)
    free = explored.take(model.concepts.classify(explored.features()) == int(Concept.NO_BLOCK))
    assert len(free) > 0
    figures = analysis_figures(model, free, tmp_path, tower_seed=1000)
    assert set(figures.skipped) == {"fig4a", "fig4b"}
    assert "no in-contact samples" in figures.skipped["fig4a"]
    assert figures.friction_cone is None and "fig3" in figures.files
    with pytest.raises(ValueError, match="at least one transition"):
        analysis_figures(model, free.take(np.zeros(len(free), bool)), tmp_path, tower_seed=1000)
