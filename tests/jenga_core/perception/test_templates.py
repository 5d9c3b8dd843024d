from __future__ import annotations

import numpy as np
import pytest

from jenga_core.perception.camera import Camera, patch_offset
from jenga_core.perception.hmm import HMMConfig, grid_window
from jenga_core.perception.layout import layout_centre, nominal_slots
from jenga_core.perception.templates import BlockTemplate, observation_score, occluder_mask
from jenga_core.sim.blocks import BlockId, Position
from tests.conftest import SettledTower


def test_score_of_masks() -> None:
    m = np.zeros((40, 40), bool)
    m[10:20, 10:30] = True
    assert observation_score(m, m, 10.0) == pytest.approx(3.0)
    shifted = np.roll(m, 2, axis=1)
    s = observation_score(m, shifted, 10.0)
    # IoU 180/220 both for the masks and their boxes; boundary pixels 2 px apart on the sides.
    assert 2 * 180 / 220 + 180 / 220 - 5 * 0.2 < s < 3 * 180 / 220
    assert observation_score(m, np.zeros_like(m), 10.0) == pytest.approx(-5.0)


@pytest.mark.parametrize("block", [BlockId(4, Position.MIDDLE), BlockId(7, Position.RIGHT)])
def test_true_state_scores_highest(settled_tower: SettledTower, block: BlockId) -> None:
    sim = settled_tower.fresh()
    cam = Camera.from_sim(sim)
    slots = nominal_slots(sim.spec)
    offset = patch_offset(cam, layout_centre(slots))
    occ = occluder_mask(cam, slots, slots[block.index], offset, (280, 280))
    template = BlockTemplate(slots[block.index], cam, offset, (280, 280), occ)
    truth = np.array([0.012, 0.0, np.deg2rad(3.0)])
    observed = template.mask(truth)
    assert observed.any()
    grid = grid_window(truth, (3, 2, 2), HMMConfig())
    scores = template.score(observed, grid)
    best = grid[int(np.argmax(scores))]
    assert np.allclose(best, truth)
    assert scores.max() == pytest.approx(3.0)


def test_occluders_hide_the_block_behind(settled_tower: SettledTower) -> None:
    sim = settled_tower.fresh()
    cam = Camera.from_sim(sim)
    slots = nominal_slots(sim.spec)
    offset = patch_offset(cam, layout_centre(slots))
    middle = slots[BlockId(4, Position.MIDDLE).index]
    right = slots[BlockId(4, Position.RIGHT).index]
    full = BlockTemplate(middle, cam, offset, (280, 280)).mask(np.zeros(3))
    hidden = BlockTemplate(middle, cam, offset, (280, 280), occluder_mask(cam, slots, middle, offset, (280, 280)))
    visible = hidden.mask(np.zeros(3))
    assert 0 < visible.sum() < 0.5 * full.sum()  # only its end face shows
    right_visible = BlockTemplate(right, cam, offset, (280, 280), occluder_mask(cam, slots, right, offset, (280, 280)))
    assert right_visible.mask(np.zeros(3)).sum() > visible.sum()  # the right block shows a side too
