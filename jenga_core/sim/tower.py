"""The simulated Jenga rig: a MuJoCo tower of free blocks and a force-sensing fingertip probe.

Physics apart from task (dm_control style): this module steps the model that
:mod:`jenga_core.sim.scene` builds from a :class:`~jenga_core.sim.blocks.TowerSpec` and exposes
named accessors; what a push or a game does with it lives in ``jenga_core.primitives`` and
``jenga_core.game``. The scene's names (:class:`FingerConfig`, :func:`build_model`, the rig
camera's pose) are importable from here too.

Frames and units: world frame, z up, table top at z = 0; metres, radians, newtons, seconds.
Block poses are the pose of the block's centre; a block's local x axis is its long axis.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np

from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.physics import PhysicsConfig
from jenga_core.sim.scene import RIG_CAMERA_EULER, RIG_CAMERA_POS, FingerConfig, build_model, rig_camera_quat

__all__ = [
    "RADIUS_OF_GYRATION",
    "RIG_CAMERA_EULER",
    "RIG_CAMERA_POS",
    "BlockPose",
    "FingerConfig",
    "SimulationUnstable",
    "Snapshot",
    "TowerSim",
    "TowerSpec",
    "build_model",
    "rig_camera_quat",
]

RADIUS_OF_GYRATION = 0.023
"""Block radius of gyration (metres): turns rotations into distances (the paper's Fig. 6)."""


@dataclass(frozen=True)
class BlockPose:
    """A block's pose in the world frame: centre position (3,) in metres, quaternion (w, x, y, z)."""

    position: np.ndarray
    quaternion: np.ndarray

    @property
    def yaw(self) -> float:
        """Rotation about world z of the block's long axis, radians."""
        w, x, y, z = self.quaternion
        return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))

    def planar(self) -> np.ndarray:
        """``q = (x, y, z, theta_z)``, the paper's block configuration."""
        return np.array([*self.position, self.yaw])


@dataclass(frozen=True)
class Snapshot:
    """A full copy of the simulation state (``mj_getState``) plus the reference tower."""

    state: np.ndarray
    ref_pos: np.ndarray
    ref_quat: np.ndarray


def _quat_angle(q_now: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Rotation angle (radians) between unit quaternions, row by row; shapes (n, 4) -> (n,)."""
    dots = np.abs(np.sum(q_now * q_ref, axis=1))
    return 2.0 * np.arccos(np.clip(dots, -1.0, 1.0))


_SLEEP = int(mujoco.mjtEnableBit.mjENBL_SLEEP)


class SimulationUnstable(RuntimeError):  # noqa: N818 - reads as what happened
    """The physics went unstable (NaN or runaway state, a block flung off): the step that
    found it says where; the sim must be reset or rebuilt before it is stepped again."""


_BAD_STATE = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)


def _rotational_dofs(model: mujoco.MjModel) -> np.ndarray:
    """(nv,) bool: which degrees of freedom turn (rad/s) rather than slide (m/s)."""
    spin = np.zeros(model.nv, bool)
    turns = {
        mujoco.mjtJoint.mjJNT_FREE: (3, 6),
        mujoco.mjtJoint.mjJNT_BALL: (0, 3),
        mujoco.mjtJoint.mjJNT_HINGE: (0, 1),
    }
    for j in range(model.njnt):
        span = turns.get(mujoco.mjtJoint(model.jnt_type[j]))
        if span is not None:
            spin[model.jnt_dofadr[j] + span[0] : model.jnt_dofadr[j] + span[1]] = True
    return spin


class TowerSim:
    """A simulated tower and probe, with named accessors.

    The tower is settled on construction and that rest state is the *unperturbed tower* that
    :meth:`tower_perturbation` measures against (:meth:`set_reference` moves it, e.g. after a
    block is placed on top).

    Not thread-safe: one thread steps one ``TowerSim``.
    """

    def __init__(
        self,
        spec: TowerSpec,
        physics: PhysicsConfig | None = None,
        finger: FingerConfig | None = None,
        settle_time: float = 1.0,
    ) -> None:
        self.spec = spec
        self.physics = physics or PhysicsConfig()
        self.finger = finger or FingerConfig()
        self.model = build_model(spec, self.physics, self.finger)
        self.data = mujoco.MjData(self.model)
        self.n_blocks = len(spec.blocks)
        self._body0 = self.model.body(f"block_{BlockId(0, Position.LEFT)}").id
        self._bodies = slice(self._body0, self._body0 + self.n_blocks)
        self._finger_qpos = np.array([self.model.joint(n).qposadr[0] for n in ("finger_x", "finger_y", "finger_z")])
        self._finger_dof = np.array([self.model.joint(n).dofadr[0] for n in ("finger_x", "finger_y", "finger_z")])
        self._force_adr = self.model.sensor("wrist_force").adr[0]
        self._torque_adr = self.model.sensor("wrist_torque").adr[0]
        self._tip_geom = self.model.geom("fingertip_geom").id
        self._block_geom0 = self.model.geom(f"geom_{BlockId(0, Position.LEFT)}").id
        self._block_dofs = np.array(
            [self.model.joint(f"free_{BlockId.from_index(i)}").dofadr[0] + np.arange(6) for i in range(self.n_blocks)]
        )
        self._state_kind = mujoco.mjtState.mjSTATE_INTEGRATION
        spin = _rotational_dofs(self.model)
        self._linear_dofs = np.flatnonzero(~spin)
        self._angular_dofs = np.flatnonzero(spin)
        self.collision_repairs = 0
        """How many steps met a bogus deep contact and were repaired (see :meth:`step`)."""
        self._watchers: list[Callable[[TowerSim], None]] = []
        self.teleport_finger(np.asarray(self.finger.park))
        with self.in_motion():
            self.step_for(settle_time)
        self.ref_pos = self.data.xpos[self._bodies].copy()
        self.ref_quat = self.data.xquat[self._bodies].copy()

    # -- time ---------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time, seconds."""
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (``n * physics.timestep`` seconds).

        Each step runs as ``mj_step1`` (positions, collision, constraints) and ``mj_step2``
        (forces, integration), the same computation as ``mj_step``. Between the two, a
        contact deeper than ``physics.max_penetration`` is taken for a narrow-phase failure:
        one block of it is lifted by a micrometre (far below any tolerance of the tower) and
        collision is run again, so that a bogus contact never reaches the solver.
        :attr:`collision_repairs` counts these repairs.

        After each step the state is checked: a non-finite state (which MuJoCo would silently
        reset to the initial tower), a speed above ``physics.max_speed`` or ``physics.max_spin``
        or a coordinate beyond ``physics.max_distance`` raises :class:`SimulationUnstable` from
        that step.
        """
        model, data = self.model, self.data
        limit = -self.physics.max_penetration
        watchers = self._watchers
        max_speed, max_spin, max_distance = self.physics.max_speed, self.physics.max_spin, self.physics.max_distance
        linear, angular = self._linear_dofs, self._angular_dofs
        for _ in range(n):
            mujoco.mj_step1(model, data)
            if data.ncon and data.contact.dist[: data.ncon].min() < limit:
                self._repair_collision(limit)
            mujoco.mj_step2(model, data)
            # NaN fails both comparisons, so "not <=" catches it too
            qvel = data.qvel
            if not (
                np.abs(qvel[linear]).max() <= max_speed
                and np.abs(qvel[angular]).max() <= max_spin
                and np.abs(data.qpos).max() <= max_distance
            ) or any(data.warning[w].number for w in _BAD_STATE):
                self._unstable()
            for watcher in watchers:
                watcher(self)

    def _unstable(self) -> None:
        model, data = self.model, self.data
        bad = [str(w).split("_")[-1] for w in _BAD_STATE if data.warning[w].number]
        for w in _BAD_STATE:  # counted once: a reset tower steps clean again
            data.warning[w].number = 0
        qpos, qvel = np.abs(data.qpos), np.abs(data.qvel)
        if not np.abs(qpos).max() <= self.physics.max_distance:
            index = int(np.argmax(np.where(np.isfinite(qpos), qpos, np.inf)))
            joint = int(np.searchsorted(model.jnt_qposadr, index, side="right") - 1)
            what = f"body {model.body(int(model.jnt_bodyid[joint])).name!r} at {qpos[index]:.3g} m"
        else:
            dof = int(np.argmax(np.where(np.isfinite(qvel), qvel, np.inf)))
            what = f"body {model.body(int(model.dof_bodyid[dof])).name!r} at {qvel[dof]:.3g} m/s or rad/s"
        raise SimulationUnstable(
            f"the simulation went unstable at t = {self.time:.3f} s: {what}"
            + (f", MuJoCo warnings {bad}" if bad else "")
            + "; reset the session (or rebuild the tower) before going on"
        )

    def watch(self, callback: Callable[[TowerSim], None]) -> Callable[[], None]:
        """Call ``callback(sim)`` after every physics step from now on (a live viewer, a
        cancel check); returns a function that stops it. The callback runs inside the physics
        loop: it must be quick (a viewer throttles and copies what it needs), and an exception
        it raises propagates out of the step that called it."""
        self._watchers.append(callback)

        def stop() -> None:
            if callback in self._watchers:
                self._watchers.remove(callback)

        return stop

    def _repair_collision(self, limit: float) -> None:
        """Lift one block of each bogus contact by a micrometre (then ten) and collide again."""
        for nudge in (1e-6, 1e-5, 1e-5):
            n = self.data.ncon
            deep = np.flatnonzero(self.data.contact.dist[:n] < limit)
            if deep.size == 0:
                return
            self.collision_repairs += 1
            for i in deep:
                body = max(
                    self.model.geom_bodyid[self.data.contact.geom1[i]],
                    self.model.geom_bodyid[self.data.contact.geom2[i]],
                )
                if self._body0 <= body < self._body0 + self.n_blocks:
                    adr = self.model.jnt_qposadr[self.model.body_jntadr[body]]
                    self.data.qpos[adr + 2] += nudge
            mujoco.mj_step1(self.model, self.data)

    def step_for(self, duration: float) -> None:
        """Advance by ``duration`` seconds, rounded to whole steps."""
        n = round(duration / self.physics.timestep)
        if n > 0:
            self.step(n)

    @contextmanager
    def in_motion(self) -> Iterator[None]:
        """Within this block the tower is being acted on or is settling (a push, a grasp, the
        settle after construction or after a placement): the solver uses
        ``physics.motion_noslip_iterations`` instead of ``physics.noslip_iterations``, the
        setting for a tower left alone."""
        self.model.opt.noslip_iterations = self.physics.motion_noslip_iterations
        try:
            yield
        finally:
            self.model.opt.noslip_iterations = self.physics.noslip_iterations

    @contextmanager
    def resting(self) -> Iterator[None]:
        """Within this block the tower is left to come to rest (settling between a game's actions):
        with ``physics.sleep`` MuJoCo's sleeping islands are enabled, so that trees slower than
        ``physics.sleep_tolerance`` stop being integrated and a resting tower costs almost nothing to
        step. On the way out every tree is woken again: pushes, grasps and the tower left alone (the
        drift check) run on the awake physics, as they do without sleeping."""
        if not self.physics.sleep:
            yield
            return
        opt = self.model.opt
        opt.sleep_tolerance = self.physics.sleep_tolerance
        opt.enableflags |= _SLEEP
        try:
            yield
        finally:
            opt.enableflags &= ~_SLEEP
            mujoco.mj_forward(self.model, self.data)

    @property
    def awake_blocks(self) -> int:
        """How many blocks the physics integrates now (all of them unless :meth:`resting`)."""
        awake = self.data.body_awake[self._bodies]
        return int(np.count_nonzero(awake))

    def block_speeds(self) -> np.ndarray:
        """Each block's speed, shape (n_blocks,), m/s: its centre's linear speed plus its angular
        speed times the radius of gyration (0.023 m), a bound on the speed of any of its points."""
        vel = self.data.qvel[self._block_dofs]  # (n, 6): free joints, linear (world) then angular
        lin = np.linalg.norm(vel[:, :3], axis=1)
        ang = np.linalg.norm(vel[:, 3:], axis=1)
        return lin + RADIUS_OF_GYRATION * ang

    def snapshot(self) -> Snapshot:
        size = mujoco.mj_stateSize(self.model, self._state_kind)
        state = np.empty(size)
        mujoco.mj_getState(self.model, self.data, state, self._state_kind)
        return Snapshot(state, self.ref_pos.copy(), self.ref_quat.copy())

    def restore(self, snap: Snapshot) -> None:
        mujoco.mj_setState(self.model, self.data, snap.state, self._state_kind)
        self.ref_pos = snap.ref_pos.copy()
        self.ref_quat = snap.ref_quat.copy()
        mujoco.mj_forward(self.model, self.data)

    # -- blocks -------------------------------------------------------------------------
    def block_body(self, block: BlockId) -> int:
        return self._body0 + block.index

    def block_pose(self, block: BlockId) -> BlockPose:
        """Pose of ``block``'s centre in the world frame."""
        b = self.block_body(block)
        return BlockPose(self.data.xpos[b].copy(), self.data.xquat[b].copy())

    def block_positions(self) -> np.ndarray:
        """All block centres, shape (n_blocks, 3), metres, world frame, layer-major."""
        return self.data.xpos[self._bodies].copy()

    def block_quaternions(self) -> np.ndarray:
        """All block orientations, shape (n_blocks, 4), (w, x, y, z)."""
        return self.data.xquat[self._bodies].copy()

    def block_displacements(self) -> np.ndarray:
        """Each block's displacement from the unperturbed tower, shape (n_blocks,), metres.

        Translation of the centre plus rotation angle times the radius of gyration
        (0.023 m), combined as the Euclidean norm ``sqrt(|dx|^2 + (r_g * dtheta)^2)``.
        """
        dpos = np.linalg.norm(self.data.xpos[self._bodies] - self.ref_pos, axis=1)
        dang = _quat_angle(self.data.xquat[self._bodies], self.ref_quat)
        return np.sqrt(dpos**2 + (RADIUS_OF_GYRATION * dang) ** 2)

    def tower_perturbation(self, exclude: BlockId | None = None) -> float:
        """Perturbation ``p_t`` of the tower, metres.

        The mean, over every block except ``exclude`` (the block being pushed), of the
        block's displacement from the unperturbed tower as defined in
        :meth:`block_displacements` (translation and radius-of-gyration-scaled rotation).
        """
        d = self.block_displacements()
        if exclude is not None:
            d = np.delete(d, exclude.index)
        return float(d.mean())

    def _top_up_axis(self, mats: np.ndarray) -> np.ndarray:
        top = self.spec.layers - 1
        up = mats[3 * top : 3 * top + 3, :, 2].mean(axis=0)
        return up / np.linalg.norm(up)

    def tower_tilt(self) -> float:
        """Tilt of the tower against the unperturbed tower, radians.

        The angle between the mean up-axis (local z) of the original top layer's blocks now
        and in the unperturbed tower; the top layers are never played, so they stay there.
        """
        now = self.data.xmat[self._bodies].reshape(-1, 3, 3)
        ref = np.empty((self.n_blocks, 9))
        for i in range(self.n_blocks):
            mujoco.mju_quat2Mat(ref[i], self.ref_quat[i])
        c = np.dot(self._top_up_axis(now), self._top_up_axis(ref.reshape(-1, 3, 3)))
        return float(np.arccos(np.clip(c, -1.0, 1.0)))

    def teleport_block(self, block: BlockId, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Put ``block`` at a pose (world frame; centre (3,) metres, quaternion (w, x, y, z)), at rest.

        For the robot's transfers of a grasped block through free space, and for tests;
        contact with the tower is always made by stepping the physics.
        """
        joint = self.model.joint(f"free_{block}")
        adr, dof = joint.qposadr[0], joint.dofadr[0]
        self.data.qpos[adr : adr + 3] = position
        self.data.qpos[adr + 3 : adr + 7] = quaternion
        self.data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_reference(self) -> None:
        """Make the present pose of every block the unperturbed tower."""
        self.ref_pos = self.data.xpos[self._bodies].copy()
        self.ref_quat = self.data.xquat[self._bodies].copy()

    def set_block_reference(self, block: BlockId) -> None:
        """Make ``block``'s present pose its reference (after it was moved on purpose)."""
        b = self.block_body(block)
        self.ref_pos[block.index] = self.data.xpos[b]
        self.ref_quat[block.index] = self.data.xquat[b]

    # -- probe --------------------------------------------------------------------------
    def finger_position(self) -> np.ndarray:
        """Fingertip centre, world frame, metres, shape (3,): the robot's pose."""
        return self.data.qpos[self._finger_qpos].copy()

    def finger_target(self) -> np.ndarray:
        """Where the fingertip servos are driving, world frame, metres, shape (3,)."""
        return self.data.ctrl[:3].copy()

    def set_finger_target(self, target: np.ndarray) -> None:
        """Drive the fingertip servos towards ``target`` (3,), world frame, metres."""
        self.data.ctrl[:3] = target

    def teleport_finger(self, position: np.ndarray) -> None:
        """Put the probe at ``position`` at rest, servos holding it there.

        Only for moves through free space (the robot's collision-free transfer motions);
        contact is always made by stepping the servos.
        """
        self.data.qpos[self._finger_qpos] = position
        self.data.qvel[self._finger_dof] = 0.0
        self.data.ctrl[:3] = position
        mujoco.mj_forward(self.model, self.data)

    def finger_force(self) -> np.ndarray:
        """Force the probe applies to what it touches, newtons, world frame, shape (3,).

        Read from the wrist force/torque sensor (the interaction force between the wrist
        and the fingertip body), so it includes the fingertip's own inertia, as a real
        wrist sensor does; the vertical component also carries the fingertip's weight.
        """
        return self.data.sensordata[self._force_adr : self._force_adr + 3].copy()

    def finger_torque(self) -> np.ndarray:
        """Wrist torque about the fingertip centre, N m, world frame, shape (3,)."""
        return self.data.sensordata[self._torque_adr : self._torque_adr + 3].copy()

    def finger_contacts(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """Contacts of the fingertip: (block index or -1, contact frame (3, 3), force (3,)).

        The force is in the contact frame, normal first (``mj_contactForce``); ground truth
        for tests, not something the robot senses.
        """
        out: list[tuple[int, np.ndarray, np.ndarray]] = []
        f6 = np.zeros(6)
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if self._tip_geom not in (c.geom1, c.geom2):
                continue
            other = c.geom2 if c.geom1 == self._tip_geom else c.geom1
            idx = other - self._block_geom0
            block = idx if 0 <= idx < self.n_blocks else -1
            mujoco.mj_contactForce(self.model, self.data, i, f6)
            out.append((block, c.frame.reshape(3, 3).copy(), f6[:3].copy()))
        return out

    def block_loads(self) -> np.ndarray:
        """Normal force (N) each block carries from the layer above, shape (n_blocks,).

        Ground truth from the contact solver, for analysis: the physics never reads it.
        """
        load = np.zeros(self.n_blocks)
        f6 = np.zeros(6)
        g0 = self._block_geom0
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            b1, b2 = c.geom1 - g0, c.geom2 - g0
            if not (0 <= b1 < self.n_blocks and 0 <= b2 < self.n_blocks):
                continue
            l1, l2 = b1 // 3, b2 // 3
            if l1 == l2:
                continue
            mujoco.mj_contactForce(self.model, self.data, i, f6)
            load[b1 if l1 < l2 else b2] += f6[0]
        return load
