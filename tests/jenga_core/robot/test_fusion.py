"""Beliefs from vision only, force only and both on the same perceived pushes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jenga_core.concepts.concept import Concept
from jenga_core.inference.belief import InferenceConfig
from jenga_core.models.hma import HMAModel
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.robot.fusion import (
    CHANNELS,
    FORCE_FIELDS,
    PUSHES,
    UNINFORMATIVE,
    VISION_FIELDS,
    FusionResult,
    channel_config,
    fusion_beliefs,
    plot_fusion,
)

MODEL = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"
SEED = 1
RETRAINED = pytest.mark.xfail(
    strict=True,
    reason=(
        "the shipped model remade by its recipe under MuJoCo 4.2.0 (9ca14b1) does not reproduce the senses "
        "experiment found with the model before it: on towers 1 to 5 the stuck push ends at P(no move) 0.39 to "
        "0.74 with both senses (0.987 vision only, 0.91 to 0.97 force only; the old model 1.0 each), mean "
        "P(easy move) over the easy push 0.72 with both against 0.75 force only, and neither sense says no move "
        "a step before the end; an open regression of the model, not of the experiment"
    ),
)


@pytest.fixture(scope="module")
def fusion() -> FusionResult:
    return fusion_beliefs(HMAModel.load(MODEL).dynamics, SEED)


def test_channel_configs_silence_the_other_sense() -> None:
    base = InferenceConfig()
    std = base.observation_std()
    vision, force, both = (channel_config(base, c).observation_std() for c in CHANNELS)
    np.testing.assert_array_equal(both, std)
    for name in STATE_FIELDS:
        k = STATE_FIELDS.index(name)
        assert vision[k] == (UNINFORMATIVE if name in FORCE_FIELDS else std[k])
        assert force[k] == (UNINFORMATIVE if name in VISION_FIELDS else std[k])
    with pytest.raises(ValueError, match="channel"):
        channel_config(base, "smell")


@RETRAINED
def test_every_channel_ends_stuck_in_no_move_and_easy_in_easy_move(fusion: FusionResult) -> None:
    final = fusion.final()
    assert set(final) == set(PUSHES) and all(set(by) == set(CHANNELS) for by in final.values())
    for channel in CHANNELS:
        assert final["stuck"][channel][Concept.NO_MOVE] > 0.99, channel
        assert Concept(int(np.argmax(final["easy"][channel]))) == Concept.EASY_MOVE, channel
        for trace in (fusion.traces["stuck"][channel], fusion.traces["easy"][channel]):
            np.testing.assert_allclose(trace.sum(axis=1), 1.0)
            np.testing.assert_allclose(trace[0], 0.25)


@RETRAINED
def test_fusing_both_senses_is_surer_of_the_easy_block_than_either_alone(fusion: FusionResult) -> None:
    # Measured on tower 1: mean P(easy move) over the easy push 0.55 (vision), 0.51 (force), 0.71 (both).
    mean = {c: float(fusion.traces["easy"][c][:, Concept.EASY_MOVE].mean()) for c in CHANNELS}
    assert mean["both"] > max(mean["vision only"], mean["force only"]) + 0.08, mean


@RETRAINED
def test_the_filtered_force_lags_vision_on_the_stuck_push(fusion: FusionResult) -> None:
    # The stuck push trips the force limit two samples after contact; the 5 Hz low-pass filter then
    # reads a third of the true force, so vision (the block stays put while the finger advances)
    # says "no move" a step before force does. Measured on tower 1: P(no move) one step before the
    # end 0.79 with vision only, 0.00 with force only.
    trace = fusion.traces["stuck"]
    before = {c: float(trace[c][-2, Concept.NO_MOVE]) for c in CHANNELS}
    assert before["vision only"] > before["force only"] + 0.4, before
    assert fusion.first_step_above("stuck", "vision only", Concept.NO_MOVE, 0.5) == len(trace["both"]) - 2
    assert fusion.first_step_above("stuck", "force only", Concept.NO_MOVE, 0.5) == len(trace["both"]) - 1


def test_the_fusion_plot_is_a_png_of_every_push_and_channel(fusion: FusionResult, tmp_path: Path) -> None:
    path = tmp_path / "fusion.png"
    fig = plot_fusion(fusion, path)
    assert len(fig.axes) == len(PUSHES) * len(CHANNELS)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [ax.get_title() for ax in fig.axes[: len(CHANNELS)]] == list(CHANNELS)
