"""Fig. 5 of the paper: how the belief over the concept evolves during a push.

One column per push (e.g. a stuck block and a block that moves easily): on top the belief
``P(c)`` after each transition (stacked areas, one per concept), under it the force along the
push ``f_x`` (N) and the block's displacement ``q_x`` (mm) as observed, with each concept's
one-step prediction (mean and +-1 std, from the previous observation).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from jenga_core.concepts.concept import N_CONCEPTS, Concept
from jenga_core.concepts.plot import CONCEPT_COLOURS
from jenga_core.files import atomic_path
from jenga_core.inference.belief import ConceptInference, PushBuffer
from jenga_core.models.protocol import DynamicsModel
from jenga_core.primitives.records import StateIndex


def belief_trace(engine: ConceptInference, buffer: PushBuffer) -> np.ndarray:
    """The belief after each prefix of the buffer: (T + 1, 4), row 0 the prior."""
    return np.array([engine.posterior(buffer.prefix(t)).probs for t in range(len(buffer) + 1)])


def one_step_predictions(model: DynamicsModel, buffer: PushBuffer) -> tuple[np.ndarray, np.ndarray]:
    """Each concept's prediction of every observed state from the one before: mean and std
    (4, T, 9), SI units."""
    states, actions, _ = buffer.window(len(buffer))
    n = len(states)
    pred = model.predict(
        np.tile(states, (N_CONCEPTS, 1)), np.tile(actions, (N_CONCEPTS, 1)), np.repeat(np.arange(N_CONCEPTS), n)
    )
    return pred.mean.reshape(N_CONCEPTS, n, -1), pred.std.reshape(N_CONCEPTS, n, -1)


def plot_belief_evolution(
    pushes: Mapping[str, PushBuffer],
    engine: ConceptInference,
    model: DynamicsModel,
    path: Path,
    *,
    title: str = "Belief over the concept during a push",
) -> Path:
    """Write the figure as a PNG at ``path`` (folders made as needed) and return the path.

    ``pushes`` maps a column title (e.g. ``"stuck block"``) to the push's observations; the
    beliefs come from ``engine`` (run on every prefix), the predictions from ``model``.
    """
    if not pushes:
        raise ValueError("plot_belief_evolution needs at least one push")
    for name, buffer in pushes.items():
        if len(buffer) == 0:
            raise ValueError(f"push {name!r} has no transitions")
    fx, qx = StateIndex.F_X, StateIndex.Q_X
    fig = Figure(figsize=(5.0 * len(pushes), 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, len(pushes), squeeze=False, sharex="col")
    for col, (name, buffer) in enumerate(pushes.items()):
        probs = belief_trace(engine, buffer)
        mean, std = one_step_predictions(model, buffer)
        steps = np.arange(len(buffer) + 1)
        observed = buffer.states
        ax_belief, ax_force, ax_disp = axes[:, col]
        ax_belief.stackplot(
            steps,
            probs.T,
            colors=[CONCEPT_COLOURS[c] for c in Concept],
            labels=[c.label for c in Concept],
            alpha=0.85,
        )
        ax_belief.set_ylim(0.0, 1.0)
        ax_belief.set_title(name)
        ax_belief.set_ylabel("P(concept)")
        for ax, field, scale, unit in ((ax_force, fx, 1.0, "f_x (N)"), (ax_disp, qx, 1e3, "q_x (mm)")):
            for c in Concept:
                m = scale * mean[int(c), :, field]
                s = scale * std[int(c), :, field]
                ax.plot(steps[1:], m, "--", color=CONCEPT_COLOURS[c], lw=1.2, label=f"predicted: {c.label}")
                ax.fill_between(steps[1:], m - s, m + s, color=CONCEPT_COLOURS[c], alpha=0.15, lw=0)
            ax.plot(steps, scale * observed[:, field], "k.-", lw=1.5, label="observed")
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
        ax_disp.set_xlabel("step (1 mm of finger travel)")
        ax_disp.xaxis.set_major_locator(MaxNLocator(integer=True))
        if col == 0:
            ax_belief.legend(loc="lower left", fontsize="small")
            ax_force.legend(loc="upper left", fontsize="x-small")
    fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    return path
