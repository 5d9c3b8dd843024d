"""Seeing and feeling together: the belief over a pushed block's concept from vision only, force
only, and both, on the same recorded pushes (the paper's claim that the two senses complement
each other).

The pushes are the paper's Fig. 5 cases (:func:`jenga_core.game.movability.example_pushes`: a stuck
block and an easy one), pushed again on the same settled tower with a
:class:`~jenga_core.robot.perceived.PerceivedState` estimating every state the way the emulated rig
sees it. The inference (:class:`~jenga_core.inference.exact.ExactInference`) then runs three times
on the same observations, with a channel made uninformative by giving it an observation std of
:data:`UNINFORMATIVE` (thousands of metres or newtons): its Gaussian likelihood is then the same
for every concept, so it carries no evidence.

- **vision only**: the force ``(f_x, f_y)`` uninformative; the camera's ``q`` and ``p`` speak.
- **force only**: ``q`` and ``p`` uninformative; the force speaks.
- **both**: every channel at its measured noise.

The camera's ``q`` is tracked from the images alone here (``TrackerConfig.use_fingertip`` off):
robot games hold the tracked block against the fingertip, which mixes the robot's own pose into
"vision" and would blur the comparison of the senses. The robot's own pose ``J`` (proprioception)
stays in all three as a state field. The observed state is still the
model's input in every variant (the dynamics model predicts from the full observed state); only
the evidence is removed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.files import atomic_path
from jenga_core.game.movability import ProbeConfig, example_pushes
from jenga_core.inference.belief import InferenceConfig, PushBuffer
from jenga_core.inference.exact import ExactInference
from jenga_core.models.protocol import DynamicsModel
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.tracker import TrackerConfig
from jenga_core.primitives.push import ConstantPush
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.robot.perceived import (
    MeasuredInferenceConfig,
    ObservedPush,
    PerceivedConfig,
    PerceivedState,
    measured_inference_config,
    observed_push,
)
from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.tower import TowerSim

UNINFORMATIVE = 1e3
"""Observation std (SI units: metres, newtons, radians) of a channel left out of the evidence."""

VISION_FIELDS: tuple[str, ...] = ("q_x", "q_y", "q_z", "q_theta", "p")
FORCE_FIELDS: tuple[str, ...] = ("f_x", "f_y")
CHANNELS: tuple[str, ...] = ("vision only", "force only", "both")
"""The three ways of sensing, in plot order."""
PUSHES: tuple[str, ...] = ("stuck", "easy")

_COLOURS = {
    Concept.NO_BLOCK: "#999999",
    Concept.NO_MOVE: "#d62728",
    Concept.EASY_MOVE: "#2ca02c",
    Concept.HARD_MOVE: "#ff7f0e",
}


def channel_config(config: InferenceConfig, channel: str) -> MeasuredInferenceConfig:
    """``config``'s inference model with the observation noise of ``channel`` (one of
    :data:`CHANNELS`): the other sense's fields at :data:`UNINFORMATIVE`."""
    if channel not in CHANNELS:
        raise ValueError(f"channel must be one of {CHANNELS}, got {channel!r}")
    std = config.observation_std().copy()
    off = {"vision only": FORCE_FIELDS, "force only": VISION_FIELDS, "both": ()}[channel]
    for name in off:
        std[STATE_FIELDS.index(name)] = UNINFORMATIVE
    return MeasuredInferenceConfig(
        window=config.window,
        concentration=config.concentration,
        noise=config.noise,
        min_std=config.min_std,
        std=tuple(float(s) for s in std),
    )


def belief_trace(
    dynamics: DynamicsModel, observed: np.ndarray, actions: np.ndarray, config: InferenceConfig
) -> np.ndarray:
    """P(concept) after each prefix of a push, (T + 1, 4) in Concept order (row 0 the uniform prior),
    from observed states (T + 1, 9) and the actions (T, 3) between them."""
    observed = np.asarray(observed, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if len(observed) != len(actions) + 1:
        raise ValueError(f"need one more state than actions, got {len(observed)} and {len(actions)}")
    inference = ExactInference(dynamics, config)
    buffer = PushBuffer(observed[0])
    rows = [inference.posterior(buffer).probs]
    for action, y in zip(actions, observed[1:], strict=True):
        buffer.append(action, y)
        rows.append(inference.posterior(buffer).probs)
    return np.array(rows).reshape(-1, N_CONCEPTS)


@dataclass(frozen=True, eq=False)
class FusionResult:
    """Beliefs on the example pushes of tower ``seed``: ``traces[push][channel]`` (T + 1, 4) for push
    in :data:`PUSHES` and channel in :data:`CHANNELS`; ``pushes[push]`` the observed push;
    ``config`` the inference model of "both" (observation noise measured on these pushes unless
    given)."""

    seed: int
    pushes: dict[str, ObservedPush]
    traces: dict[str, dict[str, np.ndarray]]
    config: InferenceConfig

    def final(self) -> dict[str, dict[str, np.ndarray]]:
        """The belief (4,) after each push's last sample, per push and channel."""
        return {p: {c: t[-1].copy() for c, t in by.items()} for p, by in self.traces.items()}

    def first_step_above(self, push: str, channel: str, concept: Concept, level: float) -> int | None:
        """The first transition count at which P(``concept``) exceeds ``level``, or None."""
        above = np.flatnonzero(self.traces[push][channel][:, int(concept)] > level)
        return int(above[0]) if above.size else None


def observe_example_pushes(
    seed: int,
    segmenter: Segmenter | None = None,
    perceived: PerceivedConfig | None = None,
    probe: ProbeConfig | None = None,
) -> dict[str, ObservedPush]:
    """The stuck and the easy push of ``example_pushes(seed)``, pushed again on the same settled tower
    (restored before each) with a :class:`PerceivedState` seeing them: ``{"stuck": ..., "easy": ...}``.
    ``perceived`` defaults to tracking from the camera alone (see the module docstring)."""
    probe = probe or ProbeConfig()
    perceived = perceived or PerceivedConfig(tracker=TrackerConfig(use_fingertip=False))
    records = example_pushes(seed, probe)
    sim = TowerSim(TowerSpec.sample(seed, probe.tower), probe.physics, settle_time=probe.settle_time)
    rest = sim.snapshot()
    out: dict[str, ObservedPush] = {}
    with PerceivedState(segmenter, perceived) as observer:
        observer.attach(sim)
        for name, record in zip(PUSHES, records, strict=True):
            sim.restore(rest)
            observer.force.reset()
            block = BlockId(record.layer, Position(record.position))
            out[name] = observed_push(
                sim, block, observer, ConstantPush(), probe.push, goal_displacement=probe.movable_displacement
            )
    return out


def fusion_beliefs(
    dynamics: DynamicsModel,
    seed: int,
    *,
    inference: InferenceConfig | None = None,
    segmenter: Segmenter | None = None,
    perceived: PerceivedConfig | None = None,
) -> FusionResult:
    """Beliefs with vision only, force only and both on the example pushes of tower ``seed``.

    ``inference``: the inference model of "both"; None sets its observation noise from the errors
    the perception made on these same pushes (:func:`measured_inference_config`)."""
    pushes = observe_example_pushes(seed, segmenter, perceived)
    if inference is None:
        errors = np.vstack([p.observed - p.truth for p in pushes.values()])
        inference = measured_inference_config(errors)
    traces = {
        name: {
            channel: belief_trace(dynamics, p.observed, p.record.actions(), channel_config(inference, channel))
            for channel in CHANNELS
        }
        for name, p in pushes.items()
    }
    return FusionResult(seed, pushes, traces, inference)


def plot_fusion(result: FusionResult, path: Path | None = None) -> Figure:
    """The beliefs of a :class:`FusionResult`: one row per push (stuck, easy), one column per channel
    (vision only, force only, both), P(concept) against transitions observed. Saved as a PNG at
    ``path`` when given; returns the Figure (Agg canvas, no pyplot state)."""
    fig = Figure(figsize=(11, 5.6), dpi=110)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(PUSHES), len(CHANNELS), sharex="row", sharey=True)
    for i, name in enumerate(PUSHES):
        pushed = result.pushes[name]
        record = pushed.record
        for j, channel in enumerate(CHANNELS):
            ax = axes[i, j]
            trace = result.traces[name][channel]
            steps = np.arange(len(trace))
            for concept in Concept:
                ax.plot(steps, trace[:, int(concept)], color=_COLOURS[concept], lw=1.6, label=concept.label)
            ax.set_ylim(-0.03, 1.03)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(channel, fontsize=10)
            if j == 0:
                ax.set_ylabel(
                    f"{name}: block L{record.layer}/{record.position}\n"
                    f"{1000 * record.displacement:.1f} mm, {record.end.value}\nP(concept)",
                    fontsize=8,
                )
            if i == len(PUSHES) - 1:
                ax.set_xlabel("transitions observed")
    axes[0, -1].legend(fontsize=7, frameon=False, loc="center right")
    fig.suptitle(f"Concept beliefs from vision, force and both (tower {result.seed}, perceived state)", fontsize=11)
    fig.tight_layout()
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp)
    return fig
