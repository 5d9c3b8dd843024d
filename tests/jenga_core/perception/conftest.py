"""Frames of the shared settled tower, rendered once for the perception tests."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from jenga_core.perception.synthetic import FrameRenderer, SyntheticFrame
from tests.conftest import SettledTower


@dataclass
class PlainFrame:
    frame: SyntheticFrame
    tower: SettledTower


@pytest.fixture(scope="module")
def plain_frame(settled_tower: SettledTower) -> PlainFrame:
    sim = settled_tower.fresh()
    with FrameRenderer(sim.model, sim.spec) as renderer:
        return PlainFrame(renderer.render(sim.data), settled_tower)
