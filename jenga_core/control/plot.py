"""Fig. 6 of the paper: one controlled push, with the contact locations and headings the
controller chose at every step, and what the block did."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jenga_core.files import atomic_path
from jenga_core.primitives.records import ACTION_FIELDS, STATE_FIELDS, ActionIndex, StateIndex


def plot_controlled_push(
    states: np.ndarray, actions: np.ndarray, path: Path, title: str = "", block_width: float = 0.025
) -> Path:
    """Draw a push from its samples: ``states`` (T, 9) before each step and ``actions`` (T, 3)
    chosen (push frame, SI units), to a PNG at ``path``.

    Left: the block's face seen from above (push axis to the right), an arrow a step at the
    chosen contact location ``w`` pointing along the chosen heading ``phi``, placed at the
    finger's travel, coloured by step. Right: contact location (mm) and heading (degrees) a
    step, with the block's displacement (mm) and the push force (N) under them.
    """
    states = np.asarray(states, dtype=float).reshape(-1, len(STATE_FIELDS))
    actions = np.asarray(actions, dtype=float).reshape(-1, len(ACTION_FIELDS))
    if len(states) != len(actions) or not len(states):
        raise ValueError(f"need as many states as actions, at least one: got {len(states)} and {len(actions)}")
    steps = np.arange(len(actions))
    w_mm, phi = 1000 * actions[:, ActionIndex.W], actions[:, ActionIndex.PHI]
    travel_mm = steps.astype(float)  # one 1 mm sample a step
    fig = Figure(figsize=(10, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.1, 1.0))
    top = fig.add_subplot(grid[:, 0])
    half = 500 * block_width
    face = 1000 * states[:, StateIndex.Q_X]
    top.fill_betweenx([-half, half], face[-1], face[-1] + 75, color="#d9b382", alpha=0.5, label="block at the end")
    top.plot([face[0], face[0]], [-half, half], color="#8a6d3b", lw=2, label="face at the start")
    colours = colormaps["viridis"](np.linspace(0, 1, len(steps)))
    for t in steps:
        dx, dy = np.cos(phi[t]), np.sin(phi[t])
        top.annotate(
            "",
            xy=(travel_mm[t] - 4 + 6 * dx, w_mm[t] + 6 * dy),
            xytext=(travel_mm[t] - 4, w_mm[t]),
            arrowprops={"arrowstyle": "->", "color": colours[t], "lw": 1.2},
        )
    top.scatter(travel_mm - 4, w_mm, c=steps, cmap="viridis", s=10, zorder=3)
    top.set_xlabel("along the push (mm)")
    top.set_ylabel("contact location w (mm)")
    top.set_ylim(-half - 3, half + 3)
    top.set_title("chosen contact points and headings (arrows)", fontsize=9)
    top.legend(fontsize=7, loc="lower right", frameon=False)
    a = fig.add_subplot(grid[0, 1])
    a.plot(steps, w_mm, "o-", ms=3, label="w (mm)")
    a.plot(steps, np.degrees(phi), "s-", ms=3, label="phi (deg)")
    a.set_ylabel("action")
    a.legend(fontsize=7, frameon=False)
    b = fig.add_subplot(grid[1, 1], sharex=a)
    b.plot(steps, 1000 * states[:, StateIndex.Q_X], color="#1b9e77", label="block displacement (mm)")
    b.set_ylabel("mm")
    b.set_xlabel("step")
    b2 = b.twinx()
    b2.plot(steps, states[:, StateIndex.F_X], color="#d95f02", label="f_x (N)")
    b2.plot(steps, states[:, StateIndex.F_Y], color="#7570b3", label="f_y (N)")
    b2.set_ylabel("N")
    lines = b.get_lines() + b2.get_lines()
    b.legend(lines, [str(line.get_label()) for line in lines], fontsize=7, frameon=False, loc="upper left")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    return path
