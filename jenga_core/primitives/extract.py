"""The extract/place primitive: grasp a pushed-out block from the far side, pull it free, and
place it on top of the tower at a random free slot.

The grasp is a weld between a kinematic (mocap) gripper and the block, so the block is pulled
out through the physics: friction with its neighbours can drag the tower, a block can slip.
Once the block is clear of the tower the robot carries it through free space (a kinematic
transfer, nothing is touched on the way), lowers it onto its slot through the physics,
opens and lets the tower settle. The primitive is parametric: nothing in it is learned.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord
from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.settle import SettleConfig, settle
from jenga_core.sim.tower import BlockPose, TowerSim


@dataclass(frozen=True)
class ExtractConfig:
    """Extract/place settings (SI units)."""

    trigger_displacement: float = 0.034
    """A push hands over to extract/place once the block is out this far along its axis.

    The paper triggers at "3/4 of its length" out; a 45 mm push cannot bring a 75 mm block
    that far, so the trigger is 3/4 of the push's 45 mm travel (33.75 mm, rounded up)."""
    min_protrusion: float = 0.030
    """Extract/place refuses a block whose far end sticks out of the tower's footprint by less
    (measured along the block's slot: :func:`protrusion`)."""
    handover_margin: float = 0.002
    """A game's push hands a block over only once it protrudes this much (metres) beyond
    ``min_protrusion``: as the fingertip leaves and the tower settles, a block pushed out of a
    high layer can slide back by a couple of millimetres, and the gripper would then refuse it
    (``jenga_core/DECISIONS.md``)."""
    pull_speed: float = 0.5
    clearance: float = 0.006
    """How far beyond the tower footprint the block's near end is pulled before transfer."""
    lower_height: float = 0.001
    """The block is brought this far above its slot, then lowered onto it."""
    lower_speed: float = 0.04
    settle_time: float = 0.06
    """Time the tower is given after the gripper opens, before the result is judged (without
    ``settle``; and after a failed grasp)."""
    settle: SettleConfig | None = None
    """Judge the placement once the tower has settled (:func:`~jenga_core.sim.settle.settle`:
    every block at rest, bounded in time) instead of ``settle_time`` after the gripper opens:
    a tower still swaying then can still shed the block. None: after ``settle_time``."""
    max_grasp_slip: float = 0.005
    """The block is dropped if it lags the gripper by more than this (metres)."""
    max_placement_error: float = 0.008
    """The block counts as placed if it settles within this distance of its slot."""
    max_perturbation_increase: float = 0.002
    """Tower disturbed if the perturbation rises by more than this (metres) during the move."""


@dataclass
class TopLayout:
    """Which slots above the original tower hold placed blocks.

    A slot is ``(layer, position)`` with ``layer >= spec.layers``; new layers alternate
    orientation like the rest of the tower (layer parity decides).
    """

    first_layer: int
    occupied: dict[tuple[int, int], int] = field(default_factory=dict)
    """slot -> index of the block placed there."""

    def current_layer(self) -> int:
        if not self.occupied:
            return self.first_layer
        top = max(layer for layer, _ in self.occupied)
        full = all((top, int(p)) in self.occupied for p in Position)
        return top + 1 if full else top

    def free_slots(self) -> list[tuple[int, int]]:
        layer = self.current_layer()
        return [(layer, int(p)) for p in Position if (layer, int(p)) not in self.occupied]


def _slot_pose(sim: TowerSim, layout: TopLayout, slot: tuple[int, int], block: BlockId) -> np.ndarray:
    """Centre (3,) of ``slot`` for ``block``: on the highest support of the layer below."""
    layer, pos = slot
    if layer - 1 < sim.spec.layers:
        below = [BlockId(layer - 1, p).index for p in Position]
    else:
        below = [i for (lay, _), i in layout.occupied.items() if lay == layer - 1]
    tops = []
    for idx in below:
        spec = sim.spec.blocks[idx]
        tops.append(sim.data.xpos[sim.block_body(BlockId.from_index(idx))][2] + spec.height / 2)
    centre = np.mean(sim.data.xpos[[sim.block_body(BlockId.from_index(i)) for i in below]], axis=0)
    dim = sim.spec.block(block)
    pitch = dim.width + sim.spec.config.side_gap
    off = (pos - 1) * pitch
    x, y = (centre[0], centre[1] + off) if layer % 2 == 0 else (centre[0] + off, centre[1])
    return np.array([x, y, max(tops) + dim.height / 2])


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def extract_place(
    sim: TowerSim,
    block: BlockId,
    layout: TopLayout,
    rng: np.random.Generator,
    config: ExtractConfig | None = None,
    *,
    slot: tuple[int, int] | None = None,
) -> ExtractionRecord:
    """Extract ``block`` (already pushed out along +its axis) and place it on top.

    The top slot is ``slot`` when given (a free slot of ``layout``: a game draws it before the
    extraction), else drawn from ``rng`` among the free slots once the block is out.
    On success ``layout`` records the slot and the block's reference pose moves to it.
    Returns how it went; the robot's gripper is parked again either way.
    """
    wall0 = time.perf_counter()
    if slot is not None and slot not in layout.free_slots():
        raise ValueError(f"slot {slot} is not a free top slot (free: {layout.free_slots()})")
    record = _extract_place(sim, block, layout, rng, config or ExtractConfig(), chosen=slot)
    return replace(record, wall_time=time.perf_counter() - wall0)


def _extract_place(
    sim: TowerSim,
    block: BlockId,
    layout: TopLayout,
    rng: np.random.Generator,
    config: ExtractConfig,
    *,
    chosen: tuple[int, int] | None,
) -> ExtractionRecord:
    before = sim.tower_perturbation(exclude=block)
    pose = sim.block_pose(block)
    dim = sim.spec.block(block)
    axis = np.array([np.cos(pose.yaw), np.sin(pose.yaw), 0.0])
    footprint = _footprint_half(sim)
    free = layout.free_slots()
    if protrusion(sim, block) < config.min_protrusion or not free:
        return ExtractionRecord(
            block.layer, int(block.position), ExtractionEnd.NOT_EXTRACTABLE, None, before, float("nan")
        )

    eq = sim.model.equality(f"grasp_{block}").id
    dt = sim.physics.timestep
    sim.data.mocap_pos[0] = pose.position
    sim.data.mocap_quat[0] = pose.quaternion
    sim.data.eq_active[eq] = 1

    def fail(end: ExtractionEnd) -> ExtractionRecord:
        sim.data.eq_active[eq] = 0
        sim.data.mocap_pos[0] = sim.finger.park
        with sim.in_motion():
            sim.step_for(config.settle_time)
        return ExtractionRecord(
            block.layer, int(block.position), end, None, sim.tower_perturbation(exclude=block), float("nan")
        )

    # Pull along the axis until the near end is clear of the tower's footprint.
    clear_at = footprint + config.clearance + dim.length / 2
    need = clear_at - float(pose.position @ axis)
    n_pull = max(1, round(max(need, 0.0) / config.pull_speed / dt))
    start = pose.position.copy()
    with sim.in_motion():
        for k in range(1, n_pull + 1):
            sim.data.mocap_pos[0] = start + axis * need * k / n_pull
            sim.step()
            if np.linalg.norm(sim.data.xpos[sim.block_body(block)] - sim.data.mocap_pos[0]) > config.max_grasp_slip:
                return fail(ExtractionEnd.DROPPED)

    # Free-space transfer to just above a random free slot, turned to the slot's layer.
    slot = chosen if chosen is not None else free[int(rng.integers(len(free)))]
    target = _slot_pose(sim, layout, slot, block)
    yaw = 0.0 if slot[0] % 2 == 0 else np.pi / 2
    above = target + np.array([0.0, 0.0, config.lower_height])
    quat = _yaw_quat(yaw)
    sim.teleport_block(block, above, quat)
    sim.data.mocap_pos[0] = above
    sim.data.mocap_quat[0] = quat
    n_lower = max(1, round(config.lower_height / config.lower_speed / dt))
    with sim.in_motion():
        for k in range(1, n_lower + 1):
            sim.data.mocap_pos[0] = above - np.array([0.0, 0.0, config.lower_height * k / n_lower])
            sim.step()
        sim.data.eq_active[eq] = 0
        sim.data.mocap_pos[0] = sim.finger.park
        if config.settle is None:
            sim.step_for(config.settle_time)
    if config.settle is not None:
        settle(sim, config.settle)

    settled = sim.data.xpos[sim.block_body(block)]
    error = float(np.linalg.norm(settled - target))
    after = sim.tower_perturbation(exclude=block)
    if error > config.max_placement_error:
        return ExtractionRecord(block.layer, int(block.position), ExtractionEnd.DROPPED, slot, after, error)
    layout.occupied[slot] = block.index
    sim.set_block_reference(block)
    if after - before > config.max_perturbation_increase:
        return ExtractionRecord(block.layer, int(block.position), ExtractionEnd.TOWER_DISTURBED, slot, after, error)
    return ExtractionRecord(block.layer, int(block.position), ExtractionEnd.PLACED, slot, after, error)


def protrusion(sim: TowerSim, block: BlockId) -> float:
    """How far (metres) the far end of ``block`` sticks out of the tower's footprint, measured
    along the block's slot: its centre's travel from its slot (its reference pose) along the
    slot's long axis (the direction pushes move it), plus where its far end lay in the slot
    against the footprint's edge. Negative while it is inside. A push turns a block as it
    moves it: measured along the block's present axis instead, a block pushed 34 mm straight
    out of a side slot could read under 30 mm (the side slot's offset projected on the
    turned axis)."""
    slot_yaw = BlockPose(sim.ref_pos[block.index], sim.ref_quat[block.index]).yaw
    axis = np.array([np.cos(slot_yaw), np.sin(slot_yaw), 0.0])
    # the travel from the slot plus the far end's place in it: the centre along the slot's axis
    far_end = float(sim.block_pose(block).position @ axis) + sim.spec.block(block).length / 2
    return far_end - _footprint_half(sim)


def _footprint_half(sim: TowerSim) -> float:
    """Half the tower's footprint side (metres): half a block length, the widest."""
    return max(b.length for b in sim.spec.blocks) / 2
