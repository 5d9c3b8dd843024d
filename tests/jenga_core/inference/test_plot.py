"""Fig. 5: the belief over a stuck and an easy push, with force and displacement traces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from jenga_core.concepts.concept import Concept
from jenga_core.inference.belief import InferenceConfig, PushBuffer
from jenga_core.inference.exact import ExactInference
from jenga_core.inference.plot import belief_trace, one_step_predictions, plot_belief_evolution
from tests.jenga_core.inference.toy_model import ToyConceptModel, simulate_push, start_state

NB, NM, EM = Concept.NO_BLOCK, Concept.NO_MOVE, Concept.EASY_MOVE


def test_writes_fig5_png(tmp_path: Path) -> None:
    config = InferenceConfig()
    obs = config.observation_std()
    stuck, _ = simulate_push([NB] * 4 + [NM] * 2, obs, np.random.default_rng(0))
    easy, _ = simulate_push([NB] * 4 + [EM] * 8, obs, np.random.default_rng(1))
    model = ToyConceptModel()
    engine = ExactInference(model, config)
    out = plot_belief_evolution({"stuck block": stuck, "easy block": easy}, engine, model, tmp_path / "fig" / "f5.png")
    image = imread(out)
    assert image.shape[0] == 800 and image.shape[1] == 1000  # 8 x 10 inches at 100 dpi
    assert image[..., :3].std() > 0.05  # not blank
    trace = belief_trace(engine, easy)
    assert trace.shape == (13, 4)
    np.testing.assert_allclose(trace.sum(axis=1), 1.0)
    assert trace[-1].argmax() == EM and trace[4].argmax() == NB
    mean, std = one_step_predictions(model, easy)
    assert mean.shape == std.shape == (4, 12, 9)
    with pytest.raises(ValueError, match="no transitions"):
        plot_belief_evolution({"empty": PushBuffer(start_state())}, engine, model, tmp_path / "x.png")
