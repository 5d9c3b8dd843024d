from __future__ import annotations

import numpy as np
import pytest

from jenga_core.sim.sensing import NoiseConfig, NoisySensors, ground_truth
from tests.conftest import SettledTower


def test_zero_noise_reads_the_ground_truth(tower: SettledTower) -> None:
    sim = tower.fresh()
    quiet = NoiseConfig(force_sd=0.0, force_cutoff=0.0, position_sd=0.0, yaw_sd=0.0, finger_sd=0.0)
    reading = NoisySensors(sim, quiet, np.random.default_rng(0)).read()
    truth = ground_truth(sim)
    np.testing.assert_array_equal(reading.block_positions, truth.block_positions)
    np.testing.assert_array_equal(reading.force, truth.force)


def test_pose_noise_has_the_configured_spread(tower: SettledTower) -> None:
    sim = tower.fresh()
    sensors = NoisySensors(sim, NoiseConfig(position_sd=0.001), np.random.default_rng(1))
    truth = ground_truth(sim).block_positions
    errors = np.concatenate([(sensors.read().block_positions - truth).ravel() for _ in range(40)])
    assert abs(errors.std() - 0.001) < 0.0001
    assert abs(errors.mean()) < 0.0001


def test_low_pass_filter_cuts_force_noise(tower: SettledTower) -> None:
    sim = tower.fresh()
    raw = NoisySensors(sim, NoiseConfig(force_sd=0.1, force_cutoff=0.0), np.random.default_rng(2))
    filtered = NoisySensors(sim, NoiseConfig(force_sd=0.1, force_cutoff=2.0), np.random.default_rng(2))
    raw_f, filt_f = [], []
    for _ in range(300):
        sim.step(10)  # 20 ms between readings: 50 Hz sampling
        raw_f.append(raw.read().force[0])
        filt_f.append(filtered.read().force[0])
    # A first-order filter at 2 Hz sampled at 50 Hz passes alpha/(2-alpha) of white variance.
    dt = 0.02
    alpha = dt / (dt + 1 / (2 * np.pi * 2.0))
    expected = alpha / (2 - alpha)
    ratio = np.var(filt_f[50:]) / np.var(raw_f[50:])
    assert ratio == pytest.approx(expected, rel=0.35)
    assert ratio < 0.3


def test_negative_noise_is_refused() -> None:
    with pytest.raises(ValueError, match="force_sd"):
        NoiseConfig(force_sd=-1.0)
