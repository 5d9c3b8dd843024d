"""Play from estimated state: the perceived state against the truth, the measured observation noise,
and the HMA controller with and without an observer."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jenga_core.control.hma import HMAController
from jenga_core.game.play import GameRecord, PlayConfig, play_game
from jenga_core.inference.belief import InferenceConfig
from jenga_core.inference.exact import ExactInference
from jenga_core.models.hma import HMAModel
from jenga_core.primitives.push import PushConfig, PushObservation
from jenga_core.primitives.records import STATE_DIM, STATE_FIELDS, PushRecord
from jenga_core.robot.perceived import (
    FilteredForce,
    MeasuredInferenceConfig,
    PerceivedState,
    compare_sessions,
    hma_controller,
    measure_perception,
    measured_inference_config,
    measured_observation_std,
    observed_push,
)
from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.sensing import NoiseConfig
from tests.conftest import SettledTower

MODEL = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"
_QX, _QY, _QT, _FX = (STATE_FIELDS.index(n) for n in ("q_x", "q_y", "q_theta", "f_x"))


@pytest.fixture(scope="module")
def model() -> HMAModel:
    return HMAModel.load(MODEL)


def _loose_blocks(tower: SettledTower) -> list[BlockId]:
    return [b for b in tower.sim.spec.playable_blocks() if 2 <= b.layer <= 6 and tower.loads[b.index] < 1e-3]


def test_perceived_q_tracks_the_true_q_along_a_loose_block_push(tower: SettledTower) -> None:
    sim = tower.fresh()
    block = _loose_blocks(tower)[0]
    with PerceivedState() as observer:
        observer.attach(sim)
        pushed = observed_push(sim, block, observer, config=replace(PushConfig(), max_travel=0.025))
    truth, seen = pushed.truth, pushed.observed
    assert truth.shape == seen.shape == (len(pushed.record.samples) + 1, STATE_DIM)
    assert truth[-1, _QX] > 0.015, "the block slid out: the test follows a real motion"
    planar = np.hypot(seen[:, _QX] - truth[:, _QX], seen[:, _QY] - truth[:, _QY])
    # The tracker's grid is 2 mm and 3 degrees: measured median 1.2 mm, largest 2.3 mm, yaw 0.01 deg.
    assert np.median(planar) < 1.5e-3
    assert planar.max() < 3.5e-3
    assert np.abs(np.degrees(seen[:, _QT] - truth[:, _QT])).max() < 3.5
    assert abs(seen[-1, _QX] - truth[-1, _QX]) < 2.5e-3, "it follows the block 20 mm out"
    assert len(observer.samples) == len(truth), "every estimate logged with its truth"


def test_measure_perception_reports_per_field_errors(tower: SettledTower) -> None:
    sim = tower.fresh()
    blocks = _loose_blocks(tower)[:2]
    measured = measure_perception(sim, blocks, steps=12)
    assert measured.errors.shape[1] == STATE_DIM and len(measured.errors) == 2 * 13
    assert measured.median_abs.shape == measured.rms.shape == (STATE_DIM,)
    assert np.all(measured.rms >= measured.median_abs * 0.5)
    assert measured.median_abs[_QX] < 2e-3 and measured.median_abs[_FX] < 0.1
    assert measured.ms_per_sample > 0
    assert "q_theta" in measured.table()
    np.testing.assert_allclose(sim.block_positions(), tower.fresh().block_positions())


def test_filtered_force_is_the_sensing_layers_low_pass() -> None:
    noise = NoiseConfig(force_sd=0.0, force_cutoff=5.0)
    sensor = FilteredForce(noise, np.random.default_rng(0))
    np.testing.assert_allclose(sensor.read(np.zeros(2), 0.0), 0.0)
    dt = 0.012
    alpha = dt / (dt + 1 / (2 * np.pi * 5.0))
    np.testing.assert_allclose(sensor.read(np.array([1.0, -2.0]), dt), [alpha, -2 * alpha])
    unfiltered = FilteredForce(NoiseConfig(force_sd=0.0, force_cutoff=0.0), np.random.default_rng(0))
    unfiltered.read(np.zeros(2), 0.0)
    np.testing.assert_allclose(unfiltered.read(np.array([1.0, -2.0]), dt), [1.0, -2.0])


def test_measured_noise_grows_with_the_measured_error() -> None:
    rng = np.random.default_rng(0)
    small = rng.normal(0.0, 1e-3, (400, STATE_DIM))
    large = small * 3.0
    s_small, s_large = measured_observation_std(small), measured_observation_std(large)
    assert np.all(s_large > 2.5 * s_small)
    np.testing.assert_allclose(s_small, 1e-3, rtol=0.15)
    biased = small + 0.01
    assert np.all(measured_observation_std(biased) > 5 * s_small), "a bias is noise to the inference"
    config = measured_inference_config(large, InferenceConfig(window=3))
    assert isinstance(config, MeasuredInferenceConfig) and config.window == 3
    np.testing.assert_allclose(config.observation_std(), s_large)
    with pytest.raises(ValueError, match="shape"):
        measured_observation_std(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="9 numbers"):
        MeasuredInferenceConfig(std=(1.0, 2.0))
    with pytest.raises(ValueError, match="> 0"):
        MeasuredInferenceConfig(std=(0.0,) * STATE_DIM)


def test_the_inference_uses_the_measured_noise(model: HMAModel) -> None:
    config = MeasuredInferenceConfig(std=(0.01,) * STATE_DIM)
    np.testing.assert_array_equal(ExactInference(model.dynamics, config)._obs_std, np.full(STATE_DIM, 0.01))


class _Exact:
    """An observer that reports the truth: the observer path must then play the very same game."""

    def __init__(self) -> None:
        self.begun: list[BlockId] = []

    def begin_push(self, block: BlockId) -> None:
        self.begun.append(block)

    def observe(self, obs: PushObservation) -> np.ndarray:
        return obs.state.copy()

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        return record.samples[-1].next_state.copy() if record.samples else None


def _same_games(a: GameRecord, b: GameRecord) -> None:
    assert len(a.pushes) == len(b.pushes) and a.score == b.score
    for pa, pb in zip(a.pushes, b.pushes, strict=True):
        assert (pa.layer, pa.position, pa.end) == (pb.layer, pb.position, pb.end)
        np.testing.assert_array_equal(pa.states(), pb.states())
        np.testing.assert_array_equal(pa.actions(), pb.actions())
    for ta, tb in zip(a.belief_traces, b.belief_traces, strict=True):
        assert ta is not None and tb is not None
        np.testing.assert_array_equal(ta, tb)


def test_without_an_observer_the_controller_is_unchanged(model: HMAModel) -> None:
    play = PlayConfig(max_pushes=2)

    def controller(noise_rng: np.random.Generator | None = None, observer: _Exact | None = None) -> HMAController:
        base = hma_controller(model.dynamics, 7)
        return HMAController(base.model, base.inference, base.config, noise_rng=noise_rng, observer=observer)

    base = hma_controller(model.dynamics, 7)
    plain = play_game(1000, HMAController(base.model, base.inference, base.config), play)
    _same_games(plain, play_game(1000, controller(), play))
    exact = _Exact()
    _same_games(plain, play_game(1000, controller(observer=exact), play))
    assert exact.begun == [BlockId(p.layer, Position(p.position)) for p in plain.pushes]
    noisy = [play_game(1000, controller(noise_rng=np.random.default_rng(3)), play) for _ in range(2)]
    _same_games(noisy[0], noisy[1])
    first_noisy, first_plain = noisy[0].belief_traces[0], plain.belief_traces[0]
    assert first_noisy is not None and first_plain is not None
    assert not np.array_equal(first_noisy, first_plain), "the noise path still adds noise"


def test_hma_plays_the_same_tower_from_true_and_perceived_state(model: HMAModel) -> None:
    (result,) = compare_sessions(model.dynamics, [1000], play=PlayConfig(max_pushes=2))
    assert result.tower_seed == 1000
    assert result.sim_score == result.sim_game.score and result.rig_score == result.rig_game.score
    assert len(result.sim_game.pushes) == len(result.rig_game.pushes) == 2
    n = sum(len(p.samples) + 1 for p in result.rig_game.pushes if p.samples)
    assert result.rig_errors.shape == (n, STATE_DIM), "one estimate per state the controller saw"
    assert np.abs(result.rig_errors).max(axis=0)[_QX] > 0, "the rig's controller saw estimates, not the truth"
    assert np.median(np.abs(result.rig_errors[:, _QX])) < 3e-3
    first_sim, first_rig = result.sim_game.pushes[0], result.rig_game.pushes[0]
    assert (first_sim.layer, first_sim.position) == (first_rig.layer, first_rig.position), "same tower, same choice"
