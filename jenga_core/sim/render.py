"""Offscreen pictures of the simulated rig.

MuJoCo picks its GL back end from the ``MUJOCO_GL`` environment variable when it is first
imported; the caller (the command line) sets it. A renderer belongs to the thread that made it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from jenga_core.sim.tower import TowerSim

CAMERAS: tuple[str, ...] = ("front", "corner", "rig")


def render(sim: TowerSim, camera: str = "corner", width: int = 640, height: int = 480) -> np.ndarray:
    """An RGB picture of the rig from a named camera, shape (height, width, 3), uint8."""
    if camera not in CAMERAS:
        raise ValueError(f"unknown camera {camera!r}; choose one of {', '.join(CAMERAS)}")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    with mujoco.Renderer(sim.model, height=height, width=width) as renderer:
        renderer.update_scene(sim.data, camera=camera)
        return np.asarray(renderer.render(), dtype=np.uint8).copy()
