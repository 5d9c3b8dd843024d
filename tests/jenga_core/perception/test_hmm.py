from __future__ import annotations

import numpy as np
import pytest

from jenga_core.perception.hmm import ForwardViterbi, HMMConfig, grid_window, keep_best, penetration, viterbi


def test_beta_schedule() -> None:
    c = HMMConfig()
    assert c.beta(0) == 10.0 and c.beta(20) == 10.0
    assert c.beta(22) == 9.0 and c.beta(37) == 1.5 and c.beta(100) == 1.5


def _toy(decoy_frame: int, decoy: np.ndarray, gain: float) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """A block sliding 2 mm a frame at theta 0; every frame scores states by closeness to the truth,
    and one frame also likes a far decoy more than the truth."""
    config = HMMConfig()
    truth = np.array([[0.002 * i, 0.0, 0.0] for i in range(10)])
    cands, scores = [], []
    for i, t in enumerate(truth):
        grid = grid_window(t, (2, 1, 6), config)
        s = 3.0 - 40.0 * np.abs(grid[:, :2] - t[:2]).sum(1) - 2.0 * np.abs(grid[:, 2] - t[2])
        if i == decoy_frame:
            s = s + gain * np.exp(-np.sum(((grid - decoy) / [0.002, 0.002, 0.05]) ** 2, axis=1))
        c, s = keep_best(grid, s, config.n_best)
        cands.append(c)
        scores.append(s)
    return truth, cands, scores


def test_viterbi_rejects_a_rotation_outlier() -> None:
    truth, cands, scores = _toy(5, np.array([0.010, 0.0, np.deg2rad(18.0)]), 1.5)
    argmax = np.stack([c[np.argmax(s)] for c, s in zip(cands, scores, strict=True)])
    assert not np.allclose(argmax[5], truth[5])  # the noisy frame fools a per-frame argmax
    path = viterbi(cands, scores, HMMConfig())
    assert np.allclose(path, truth)
    online = ForwardViterbi(HMMConfig())
    for c, s in zip(cands, scores, strict=True):
        online.add(c, s)
    assert np.allclose(online.path(), path)


def test_length_unit_sets_how_strongly_translation_is_smoothed() -> None:
    """In metres (the default) a 2 mm step costs 0.003 and the observation places the block; in grid
    cells a step costs 1.4, more than this toy's observation gives, and the track lags the truth."""
    truth, cands, scores = _toy(-1, np.zeros(3), 0.0)
    assert np.allclose(viterbi(cands, scores, HMMConfig()), truth)
    lagging = viterbi(cands, scores, HMMConfig(length_unit=0.002))
    assert not np.allclose(lagging, truth)
    assert np.all(np.diff(lagging[:, 0]) >= 0)  # smoothed, not scrambled


def test_penetrating_states_are_found() -> None:
    length, width, gap = 0.075, 0.025, 0.0002
    neighbours = [(np.array([0.0, s * (width + gap), 0.0]), length, width) for s in (-1, 1)]
    states = np.array(
        [
            [0.0, 0.0, 0.0],  # in its slot
            [0.02, 0.0, 0.0],  # slid out
            [0.0, 0.002, 0.0],  # into the left/right neighbour
            [0.0, 0.0, np.deg2rad(3.0)],  # turned in its slot
            [0.08, 0.0, np.deg2rad(9.0)],  # out and clear of its neighbours: free to turn
        ]
    )
    depth = penetration(states, length, width, neighbours)
    assert depth[0] == pytest.approx(-gap) and depth[1] == pytest.approx(-gap)
    assert depth[2] == pytest.approx(0.002 - gap)
    assert depth[3] > 0.001
    assert depth[4] < 0


def test_grid_window_is_on_the_grid() -> None:
    c = HMMConfig()
    g = grid_window(np.array([0.0031, -0.0009, 0.01]), (1, 1, 1), c)
    assert g.shape == (27, 3)
    assert np.allclose(np.round(g[:, :2] / 0.002) * 0.002, g[:, :2])
    assert {round(float(x), 4) for x in g[:, 0]} == {0.002, 0.004, 0.006}
    with pytest.raises(ValueError, match="n_best"):
        HMMConfig(n_best=0)
