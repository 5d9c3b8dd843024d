"""Temporal smoothing of one block's pose over a push: an HMM on a state grid, solved by Viterbi.

As the supplement ("Perception - Temporal Smoothing"): states ``(x, y, theta)`` in the block's
layer frame on a 2 mm / 3 degree grid; for each frame only the 50 candidates with the highest
observation score ``log P(m_i|s_i)``, and only physically plausible (non-penetrating) ones; the
transition cost

    -log P(s_{i+1} | s_i) = sqrt(2 dx^2 + dy^2 + beta_i dtheta^2),
    beta_i = max(1.5, 10 - 0.5 max(0, i - 20)),

with theta in radians. The paper leaves the unit of dx, dy open. Here they are in metres by
default (``length_unit = 1``), the reading that makes the supplement's beta matter: in metres a
2 mm step costs 0.003, a 3 degree turn sqrt(10) 0.052 = 0.17, so the transition mostly forbids
jumps in rotation (strongly at the start of a push, when the segment says least, less after step
20 as blocks come out and turn) and lets the observation place the translation. ``length_unit =
0.002`` measures dx, dy in grid cells instead (a cell step costs 1.4 and translation is
smoothed strongly); ``jenga bench perception`` compares the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jenga_core.perception.layout import rectangle_corners


@dataclass(frozen=True)
class HMMConfig:
    """The HMM's grid and costs (metres, radians)."""

    grid_xy: float = 0.002
    grid_theta: float = float(np.deg2rad(3.0))
    n_best: int = 50
    """Candidates kept a frame, by observation score."""
    length_unit: float = 1.0
    """Metres per unit of dx, dy in the transition cost: 1.0 metres (the default), 0.002 grid cells."""
    beta_start: float = 10.0
    beta_min: float = 1.5
    beta_decay: float = 0.5
    beta_after: int = 20

    def __post_init__(self) -> None:
        if self.grid_xy <= 0 or self.grid_theta <= 0:
            raise ValueError(f"grid steps must be positive, got {self.grid_xy} m and {self.grid_theta} rad")
        if self.n_best < 1:
            raise ValueError(f"n_best must be at least 1, got {self.n_best}")
        if self.length_unit <= 0:
            raise ValueError(f"length_unit must be positive, got {self.length_unit}")

    def beta(self, step: int) -> float:
        """The rotation weight of the transition into frame ``step + 1`` from frame ``step`` (0-based)."""
        return max(self.beta_min, self.beta_start - self.beta_decay * max(0, step - self.beta_after))


def transition_cost(prev: np.ndarray, nxt: np.ndarray, step: int, config: HMMConfig) -> np.ndarray:
    """``-log P(s'|s)`` (n, m) from states ``prev`` (n, 3) at frame ``step`` to ``nxt`` (m, 3)."""
    d = nxt[None, :, :] - prev[:, None, :]
    dx, dy = d[..., 0] / config.length_unit, d[..., 1] / config.length_unit
    return np.sqrt(2.0 * dx**2 + dy**2 + config.beta(step) * d[..., 2] ** 2)


def grid_window(centre: np.ndarray, half: tuple[int, int, int], config: HMMConfig) -> np.ndarray:
    """Grid states (n, 3) within ``half`` = (cells in x, y, theta) of ``centre`` (3,) snapped to the
    grid (the grid is anchored at the slot: x = k * grid_xy, theta = k * grid_theta)."""
    steps = np.array([config.grid_xy, config.grid_xy, config.grid_theta])
    c = np.round(np.asarray(centre, dtype=float) / steps)
    axes = [(c[k] + np.arange(-half[k], half[k] + 1)) * steps[k] for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def penetration(
    states: np.ndarray, length: float, width: float, neighbours: list[tuple[np.ndarray, float, float]]
) -> np.ndarray:
    """How deep (metres, (n,)) the block footprint ``length`` x ``width`` at layer-frame states (n, 3)
    enters any neighbour footprint ``(state (3,), length, width)``: the smallest overlap over the
    separating axes (negative: a gap). -inf with no neighbours."""
    a = rectangle_corners(states, length, width)  # (n, 4, 2)
    worst = np.full(len(a), -np.inf)
    for n_state, n_len, n_wid in neighbours:
        b = np.broadcast_to(rectangle_corners(n_state[None], n_len, n_wid), a.shape)
        depth = np.full(len(a), np.inf)
        for poly in (a, b):
            for k in range(2):
                axis = poly[:, k + 1] - poly[:, k]
                axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
                pa = np.einsum("nij,nj->ni", a, axis)
                pb = np.einsum("nij,nj->ni", b, axis)
                overlap = np.minimum(pa.max(1), pb.max(1)) - np.maximum(pa.min(1), pb.min(1))
                depth = np.minimum(depth, overlap)
        worst = np.maximum(worst, depth)
    return worst


def finger_gap(states: np.ndarray, length: float, width: float, finger: np.ndarray, radius: float) -> np.ndarray:
    """The gap (metres, (n,)) between a fingertip sphere of ``radius`` at layer-frame point
    ``finger`` (2,) and the block footprint ``length`` x ``width`` at states (n, 3): the distance
    from the sphere's surface to the footprint, negative when the sphere enters it (by how deep)."""
    s = np.atleast_2d(np.asarray(states, dtype=float))
    d = np.asarray(finger, dtype=float)[:2][None, :] - s[:, :2]
    c, sn = np.cos(s[:, 2]), np.sin(s[:, 2])
    local = np.abs(np.stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]], axis=1))
    over = local - 0.5 * np.array([length, width])
    outside = np.linalg.norm(np.maximum(over, 0.0), axis=1)
    inside = np.minimum(np.max(over, axis=1), 0.0)
    return outside + inside - radius


def keep_best(states: np.ndarray, scores: np.ndarray, n_best: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n_best`` states (k, 3) with the highest scores, and those scores (k,), best first."""
    order = np.argsort(-scores, kind="stable")[:n_best]
    return states[order], scores[order]


def viterbi(candidates: list[np.ndarray], scores: list[np.ndarray], config: HMMConfig) -> np.ndarray:
    """The most probable state sequence (T, 3): frame ``i`` offers ``candidates[i]`` (k_i, 3) with
    observation log-likelihoods ``scores[i]`` (k_i,); transitions as :func:`transition_cost`."""
    if not candidates:
        return np.zeros((0, 3))
    if len(candidates) != len(scores):
        raise ValueError("one score array per frame of candidates")
    delta = np.asarray(scores[0], dtype=float)
    back: list[np.ndarray] = []
    for i in range(1, len(candidates)):
        total = delta[:, None] - transition_cost(candidates[i - 1], candidates[i], i - 1, config)
        arg = np.argmax(total, axis=0)
        back.append(arg)
        delta = total[arg, np.arange(total.shape[1])] + scores[i]
    path = [int(np.argmax(delta))]
    for arg in reversed(back):
        path.append(int(arg[path[-1]]))
    path.reverse()
    return np.stack([candidates[i][k] for i, k in enumerate(path)])


class ForwardViterbi:
    """Viterbi run as frames arrive: :meth:`add` a frame's candidates and scores, read the filtered
    best state of the latest frame (:attr:`best`), and :meth:`path` the smoothed track at any time."""

    def __init__(self, config: HMMConfig) -> None:
        self.config = config
        self.candidates: list[np.ndarray] = []
        self.scores: list[np.ndarray] = []
        self._delta: np.ndarray | None = None
        self._back: list[np.ndarray] = []

    def add(self, candidates: np.ndarray, scores: np.ndarray) -> None:
        """Add frame ``len(self.candidates)``: candidates (k, 3) and their scores (k,), k >= 1."""
        if len(candidates) == 0 or len(candidates) != len(scores):
            raise ValueError("a frame needs at least one candidate and one score per candidate")
        if self._delta is None:
            self._delta = np.asarray(scores, dtype=float)
        else:
            step = len(self.candidates) - 1
            total = self._delta[:, None] - transition_cost(self.candidates[-1], candidates, step, self.config)
            arg = np.argmax(total, axis=0)
            self._back.append(arg)
            self._delta = total[arg, np.arange(total.shape[1])] + scores
        self.candidates.append(candidates)
        self.scores.append(np.asarray(scores, dtype=float))

    @property
    def best(self) -> np.ndarray:
        """The end state (3,) of the best path so far."""
        if self._delta is None:
            raise ValueError("no frame yet")
        return self.candidates[-1][int(np.argmax(self._delta))]

    def path(self) -> np.ndarray:
        """The smoothed states (T, 3) of every frame so far."""
        if self._delta is None:
            return np.zeros((0, 3))
        idx = [int(np.argmax(self._delta))]
        for arg in reversed(self._back):
            idx.append(int(arg[idx[-1]]))
        idx.reverse()
        return np.stack([self.candidates[i][k] for i, k in enumerate(idx)])
