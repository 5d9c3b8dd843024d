"""The MuJoCo scene of the simulated rig, compiled from a :class:`~jenga_core.sim.blocks.TowerSpec`:
the tower of free blocks, the table, the force-sensing fingertip probe, the grasping gripper and
the cameras.

Building the model apart from stepping it (:class:`~jenga_core.sim.tower.TowerSim`) keeps each
body's, joint's, sensor's and camera's name and setting in one place; the sim looks them up by name.

Frames and units: world frame, z up, table top at z = 0; metres, radians, newtons, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.physics import PhysicsConfig

_SETTLE_CLEARANCE = -1e-6
"""Vertical gap between layers at construction, metres. Slightly negative: every layer starts
in contact, so the tower settles under its weight instead of dropping as a column in free fall
(a 2 µm gap per layer let the top reach 0.7 m/s and scatter the top layers)."""
_HORIZONTAL_AXES = 2
"""The fingertip's horizontal joints (x, y), which come before its vertical one (z): a count."""


@dataclass(frozen=True)
class FingerConfig:
    """The fingertip probe: a sphere on three slide joints under position servos."""

    radius: float = 0.004
    mass: float = 0.005
    """Mass beyond the wrist sensor, kg (a small printed fingertip): the sensor reads its
    inertia too, about 0.01 N in free motion at this mass (0.1 N at 50 g)."""
    kp: float = 600.0
    """Servo stiffness, N/m, in the plane: the wrist's compliance. Against a stuck block the
    force climbs 0.6 N per mm of travel, so it reaches the push's force limit over two to three
    1 mm samples (as the paper's robot saw), not within one."""
    kp_vertical: float = 5000.0
    damping_ratio: float = 1.0
    park: tuple[float, float, float] = (0.0, -0.25, 0.05)
    """Where the probe waits when not in use, world frame (metres): clear of the tower."""


def _layer_yaw(layer: int) -> float:
    return 0.0 if layer % 2 == 0 else np.pi / 2


def _quat_yaw(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def build_model(spec: TowerSpec, physics: PhysicsConfig, finger: FingerConfig) -> mujoco.MjModel:
    """Compile the MuJoCo model of the tower, the table, the probe and the gripper.

    Blocks are 8-vertex convex meshes on free joints (box geoms never come to rest with
    random heights: their contact points flicker). Bodies are named ``block_L05M`` etc.
    """
    m = mujoco.MjSpec()
    m.modelname = f"jenga_tower_{spec.seed}"
    _set_options(m, physics)
    contact = {
        "condim": physics.condim,
        "solref": [physics.solref_timeconst, physics.solref_dampratio],
        "solimp": list(physics.solimp),
    }
    m.worldbody.add_light(pos=[0.3, -0.3, 0.8], dir=[-0.3, 0.3, -0.8])
    m.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.5, 0.5, 0.01],
        friction=[physics.table_friction, 0.005, 0.0001],
        rgba=[0.35, 0.38, 0.42, 1.0],
        **contact,
    )
    _add_blocks(m, spec, physics, contact)
    _add_probe(m, physics, finger, contact)
    _add_gripper(m, spec, finger)
    _add_cameras(m)
    return m.compile()


def _set_options(m: mujoco.MjSpec, physics: PhysicsConfig) -> None:
    opt = m.option
    opt.timestep = physics.timestep
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = physics.impratio
    opt.noslip_iterations = physics.noslip_iterations
    opt.noslip_tolerance = physics.noslip_tolerance
    opt.iterations = physics.iterations
    opt.tolerance = physics.tolerance
    opt.ls_iterations = physics.ls_iterations
    opt.ls_tolerance = physics.ls_tolerance
    opt.ccd_iterations = physics.ccd_iterations
    opt.ccd_tolerance = physics.ccd_tolerance
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _box_vertices(length: float, width: float, height: float) -> list[float]:
    hl, hw, hh = length / 2, width / 2, height / 2
    return [c for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1) for c in (sx * hl, sy * hw, sz * hh)]


def _add_blocks(m: mujoco.MjSpec, spec: TowerSpec, physics: PhysicsConfig, contact: dict[str, Any]) -> None:
    """Stack the layers: each layer's blocks start on the highest block of the layer below."""
    base = 0.0
    gap = spec.config.side_gap
    for layer in range(spec.layers):
        ids = [BlockId(layer, p) for p in Position]
        dims = [spec.block(b) for b in ids]
        offsets = [
            -(dims[0].width / 2 + gap + dims[1].width / 2),
            0.0,
            dims[1].width / 2 + gap + dims[2].width / 2,
        ]
        for block, dim, off in zip(ids, dims, offsets, strict=True):
            x, y = (0.0, off) if layer % 2 == 0 else (off, 0.0)
            z = base + dim.height / 2 + _SETTLE_CLEARANCE
            m.add_mesh(name=f"mesh_{block}", uservert=_box_vertices(dim.length, dim.width, dim.height))
            body = m.worldbody.add_body(name=f"block_{block}", pos=[x, y, z], quat=_quat_yaw(_layer_yaw(layer)))
            body.add_freejoint(name=f"free_{block}")
            shade = 0.05 * ((layer + int(block.position)) % 3)
            body.add_geom(
                name=f"geom_{block}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=f"mesh_{block}",
                mass=dim.mass,
                friction=[physics.block_friction, 0.005, 0.0001],
                rgba=[0.80 - shade, 0.62 - shade, 0.40 - shade, 1.0],
                **contact,
            )
        base += max(d.height for d in dims) + _SETTLE_CLEARANCE


def _add_probe(m: mujoco.MjSpec, physics: PhysicsConfig, finger: FingerConfig, contact: dict[str, Any]) -> None:
    """The fingertip: a sphere in a body under a wrist on x/y/z slide joints with position
    servos, and a force/torque sensor at the wrist (site ``wrist_ft``)."""
    wrist = m.worldbody.add_body(name="wrist", pos=[0.0, 0.0, 0.0], gravcomp=1.0)
    wrist.add_geom(
        name="wrist_geom",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.001, 0, 0],
        mass=finger.mass / 2,
        contype=0,
        conaffinity=0,
        rgba=[0.2, 0.2, 0.8, 0.0],
    )
    for axis, name in enumerate(("finger_x", "finger_y", "finger_z")):
        vec = [0.0, 0.0, 0.0]
        vec[axis] = 1.0
        wrist.add_joint(
            name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=vec, limited=mujoco.mjtLimited.mjLIMITED_FALSE
        )
    tip = wrist.add_body(name="fingertip", pos=[0.0, 0.0, 0.0], gravcomp=1.0)
    tip.add_geom(
        name="fingertip_geom",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[finger.radius, 0, 0],
        mass=finger.mass / 2,
        friction=[physics.finger_friction, 0.005, 0.0001],
        rgba=[0.15, 0.35, 0.85, 1.0],
        **contact,
    )
    tip.add_site(name="wrist_ft", pos=[0.0, 0.0, 0.0], size=[0.002, 0, 0])
    for kind, name in (
        (mujoco.mjtSensor.mjSENS_FORCE, "wrist_force"),
        (mujoco.mjtSensor.mjSENS_TORQUE, "wrist_torque"),
    ):
        m.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="wrist_ft")
    for axis, name in enumerate(("finger_x", "finger_y", "finger_z")):
        kp = finger.kp if axis < _HORIZONTAL_AXES else finger.kp_vertical
        kv = 2.0 * finger.damping_ratio * np.sqrt(kp * finger.mass)
        act = m.add_actuator(name=f"servo_{name[-1]}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, kv=kv)


def _add_gripper(m: mujoco.MjSpec, spec: TowerSpec, finger: FingerConfig) -> None:
    """A kinematic (mocap) gripper and one inactive weld per block: a grasp turns one on."""
    gripper = m.worldbody.add_body(name="gripper", mocap=True, pos=list(finger.park))
    gripper.add_geom(
        name="gripper_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.004, 0.016, 0.004],
        contype=0,
        conaffinity=0,
        rgba=[0.3, 0.3, 0.3, 0.6],
        group=3,
    )
    for layer in range(spec.layers):
        for pos in Position:
            block = BlockId(layer, pos)
            m.add_equality(
                name=f"grasp_{block}",
                type=mujoco.mjtEq.mjEQ_WELD,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1="gripper",
                name2=f"block_{block}",
                active=False,
                solref=[0.004, 1.0],
                data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0],
            )


def _add_cameras(m: mujoco.MjSpec) -> None:
    """Named cameras looking at the tower, slightly from above: ``front``, ``corner`` and
    ``rig`` (the paper's camera, for robot sessions)."""
    for cam_name, pos, yaw_deg in (("front", [0.0, -0.55, 0.16], 0.0), ("corner", [0.38, -0.38, 0.2], 45.0)):
        yaw = np.deg2rad(yaw_deg)
        # A camera looks along -z of its frame: pitch it up to the horizon, then turn it.
        pitch = np.deg2rad(85.0)
        qp = np.array([np.cos(pitch / 2), np.sin(pitch / 2), 0.0, 0.0])
        qy = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, qy, qp)
        m.worldbody.add_camera(name=cam_name, pos=pos, quat=q.tolist(), fovy=45.0)
    # The paper's camera (supplement, "Perception"): the mean of its randomised pose, Euler XYZ
    # (Blender's: R = Rz Ry Rx, looking along -z with y up, as MuJoCo's cameras do).
    m.worldbody.add_camera(
        name="rig", pos=list(RIG_CAMERA_POS), quat=rig_camera_quat(RIG_CAMERA_EULER).tolist(), fovy=45.0
    )


RIG_CAMERA_POS = (0.436, 0.408, 0.234)
"""The robot rig's camera position, metres, world frame (the tower stands at the origin)."""
RIG_CAMERA_EULER = (1.3079, 0.0510, 2.2513)
"""The rig camera's orientation as XYZ Euler angles, radians (R = Rz Ry Rx)."""


def rig_camera_quat(euler: tuple[float, float, float]) -> np.ndarray:
    """The quaternion (w, x, y, z) of XYZ Euler angles ``euler`` (radians), R = Rz Ry Rx."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for axis, angle in ((2, euler[2]), (1, euler[1]), (0, euler[0])):
        step = np.zeros(4)
        step[0] = np.cos(angle / 2)
        step[1 + axis] = np.sin(angle / 2)
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, q, step)
        q = out
    return q
