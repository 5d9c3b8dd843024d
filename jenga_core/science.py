"""The science digest: a short fixed exploration, the models learnt from it and a short game they
play, summed up in a few numbers that change whenever the science does.

:data:`jenga_core.SCIENCE_VERSION` names the science; the digest is what it computes. A test holds
the digest to the one recorded for the current version, so a change that alters samples (the
simulation, the primitives, the game, a model's fit or a controller's choice) fails it until the
version is bumped on purpose and the digest recorded again (``jenga science --json``). Sums of
states are compared to a relative 1e-6: enough to see any change of the science, not so tight
that a linear-algebra library's last bits on another CPU fail it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from jenga_core import SCIENCE_VERSION
from jenga_core.baselines.feedforward import FeedForwardConfig, FeedForwardNet
from jenga_core.baselines.mixture import MixtureConfig, MixtureOfRegressions
from jenga_core.control.hma import HMAConfig
from jenga_core.experiments.players import controller_for
from jenga_core.game.exploration import ExplorationConfig, explore_tower
from jenga_core.game.play import PlayConfig, play_game
from jenga_core.models.bnn import BNNConfig
from jenga_core.models.hma import TrainConfig, train_hma
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import PushRecord

RELATIVE_TOLERANCE = 1e-6
"""How far a digest's sums may be from the recorded ones, relative to their size."""


@dataclass(frozen=True)
class DigestConfig:
    """What the digest computes: one tower explored for ``explore_pushes`` pushes, HMA (ADVI for
    ``bnn_iterations``) and the two model-based baselines fitted on its samples, and a game of
    ``game_pushes`` pushes played by HMA on another tower."""

    explore_seed: int = 3
    explore_pushes: int = 8
    game_seed: int = 1001
    game_pushes: int = 5
    bnn_iterations: int = 300
    seed: int = 0


@dataclass(frozen=True)
class ScienceDigest:
    """``parts``: per part (``exploration``, ``models``, ``game``) named numbers: sample counts,
    push endings and scores (exact) and sums of states or predictions (to
    :data:`RELATIVE_TOLERANCE`)."""

    science_version: int
    parts: dict[str, dict[str, Any]] = field(default_factory=dict)

    def differences(self, recorded: ScienceDigest) -> list[str]:
        """What differs from ``recorded``, one line each (empty: the same science)."""
        lines = []
        if self.science_version != recorded.science_version:
            lines.append(f"science_version {self.science_version} != recorded {recorded.science_version}")
        for part in sorted(set(self.parts) | set(recorded.parts)):
            mine, theirs = self.parts.get(part, {}), recorded.parts.get(part, {})
            for key in sorted(set(mine) | set(theirs)):
                a, b = mine.get(key), theirs.get(key)
                if not _same(a, b):
                    lines.append(f"{part}.{key}: {a!r} != recorded {b!r}")
        return lines

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ScienceDigest:
        return cls(int(d["science_version"]), {str(k): dict(v) for k, v in d["parts"].items()})


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float | int) and not isinstance(b, bool):
        return math.isclose(a, float(b), rel_tol=RELATIVE_TOLERANCE, abs_tol=1e-12)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def _pushes(pushes: tuple[PushRecord, ...]) -> dict[str, Any]:
    states = np.concatenate([p.next_states() for p in pushes]) if pushes else np.zeros((0, 9))
    return {
        "samples": len(states),
        "ends": [p.end.value for p in pushes],
        "state_sums": [float(x) for x in states.sum(axis=0)],
        "displacement_sum": float(sum(p.displacement for p in pushes)),
    }


def science_digest(config: DigestConfig | None = None) -> ScienceDigest:
    """Compute the digest (about half a minute on one core)."""
    cfg = config or DigestConfig()
    explored = explore_tower(cfg.explore_seed, replace(ExplorationConfig(), max_pushes=cfg.explore_pushes))
    data = TransitionSet.from_pushes(explored.pushes)
    dynamics = BNNConfig(seed=cfg.seed, iterations=cfg.bnn_iterations)
    model, _ = train_hma(data, TrainConfig(dynamics=dynamics, seed=cfg.seed))
    probe = data.labelled_by(model.concepts)
    probe = probe.take(np.arange(len(probe)) % 7 == 0)
    mixture = MixtureOfRegressions(MixtureConfig(seed=cfg.seed))
    mixture.fit(data)
    ff = FeedForwardNet(FeedForwardConfig(seed=cfg.seed))
    ff.fit(data)
    models = {
        "concept_counts": [int(x) for x in np.bincount(probe.concepts, minlength=4)],
        "bnn_mean_sums": _sums(model.dynamics.predict(probe.states, probe.actions, probe.concepts).mean),
        "mixture_mean_sums": _sums(mixture.predict(probe.states, probe.actions).mean),
        "feedforward_mean_sums": _sums(ff.predict(probe.states, probe.actions).mean),
    }
    controller = controller_for(model, cfg.game_seed ^ cfg.seed, noise=False, config=HMAConfig())
    game = play_game(cfg.game_seed, controller, PlayConfig(max_pushes=cfg.game_pushes))
    played = _pushes(game.pushes) | {"score": game.score, "termination": game.termination.value}
    return ScienceDigest(SCIENCE_VERSION, {"exploration": _pushes(explored.pushes), "models": models, "game": played})


def _sums(values: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(values).sum(axis=0)]
