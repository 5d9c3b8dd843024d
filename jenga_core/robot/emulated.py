"""The emulated rig: the MuJoCo tower behind the robot interface, as the real rig would be.

:class:`EmulatedRig` owns a :class:`~jenga_core.sim.tower.TowerSim` built from a seed, renders
the paper's camera (``rig``: 640x480 RGB) offscreen with one persistent ``mujoco.Renderer``,
and senses through :class:`~jenga_core.sim.sensing.NoisySensors`: white force noise through a
first-order low-pass filter, and noise on the fingertip position it reports. The sensors run
at the physics rate (every step of a motion), as a real force/torque sensor streams; an
observation is the latest reading. Its ground truth (:meth:`EmulatedRig.truth`: exact block
poses and the instance segmentation of the camera image) is kept apart, for scoring and
training data only.

:func:`render_rgb` and :func:`render_segmentation` are the renderer-level functions it uses,
public for building perception training data from any camera pose.

Threads: the thread that calls :meth:`EmulatedRig.connect` owns the rig (the renderer's GL
context and the simulation are not thread-safe): ``observe``, ``send``, ``reset``, ``truth``
and ``disconnect`` must come from it. ``stop`` may come from any thread.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jenga_core.robot.interface import (
    ACTION_FEATURES,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    Capabilities,
    EmergencyStop,
    Feature,
    GroundTruth,
    Motion,
    NotConnectedError,
    RobotError,
    RobotObservation,
    observation_schema,
)
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.sensing import NoiseConfig, NoisySensors, Observation, ground_truth
from jenga_core.sim.tower import Snapshot, TowerSim

BACKGROUND = -1
"""Segmentation label of every pixel that shows no block (table, probe, sky)."""


@dataclass(frozen=True)
class EmulatedRigConfig:
    """How the emulated rig is built and how it senses (SI units; images in pixels)."""

    seed: int = 0
    """Tower seed: ``TowerSpec.sample(seed)``."""
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Force noise and filter, fingertip position noise (``finger_sd``); the block-pose noise
    of ``NoiseConfig`` is unused: the rig reports no block poses, its camera does."""
    noise_seed: int | None = None
    """Seed of the sensor noise; None uses ``seed``."""
    camera: str = "rig"
    """The model camera the rig's images come from."""
    width: int = IMAGE_WIDTH
    height: int = IMAGE_HEIGHT
    shadows: bool = False
    """Render shadows: about six times the cost of a frame (130 ms against 20 ms at 640x480
    on this lab's CPU renderer)."""
    real_time: bool = False
    """Pace motions to the wall clock: each motion takes at least its duration of wall time."""
    settle_time: float = 1.0
    """Simulated seconds the tower settles for when built, s."""
    workspace_low: tuple[float, float, float] = (-0.35, -0.35, 0.0)
    """Lower corner of the box motion targets must lie in, world frame, metres."""
    workspace_high: tuple[float, float, float] = (0.35, 0.35, 0.45)
    """Upper corner of that box, metres."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"EmulatedRigConfig image size must be positive, got {self.width}x{self.height}")
        if self.settle_time < 0:
            raise ValueError(f"EmulatedRigConfig.settle_time must be >= 0 s, got {self.settle_time}")
        if any(lo >= hi for lo, hi in zip(self.workspace_low, self.workspace_high, strict=True)):
            raise ValueError(
                f"EmulatedRigConfig workspace is empty: low {self.workspace_low}, high {self.workspace_high}"
            )


def render_rgb(renderer: mujoco.Renderer, sim: TowerSim, camera: str | int | mujoco.MjvCamera = "rig") -> np.ndarray:
    """An RGB image (renderer.height, renderer.width, 3) uint8, row 0 at the top, of ``sim``
    now from ``camera`` (a model camera's name or id, or a free ``mujoco.MjvCamera``).

    ``renderer`` must have been made for ``sim.model`` and be used from the thread that made it.
    """
    renderer.update_scene(sim.data, camera=camera)
    return np.asarray(renderer.render(), dtype=np.uint8).copy()


def _block_lookup(model: mujoco.MjModel, n_blocks: int) -> np.ndarray:
    """Block index of each geom of ``model`` (ngeom,), int32; ``BACKGROUND`` for non-block geoms."""
    lookup = np.full(model.ngeom, BACKGROUND, dtype=np.int32)
    for index in range(n_blocks):
        lookup[model.geom(f"geom_{BlockId.from_index(index)}").id] = index
    return lookup


def render_segmentation(
    renderer: mujoco.Renderer, sim: TowerSim, camera: str | int | mujoco.MjvCamera = "rig"
) -> np.ndarray:
    """The instance segmentation of :func:`render_rgb`'s image, (height, width) int32.

    Each pixel holds the index (``BlockId.index``, layer-major) of the block it shows, or
    :data:`BACKGROUND` (-1) for the table, the probe and empty space. Rendered with MuJoCo's
    segmentation rendering (each pixel's geom id and object type; block geoms are mapped to
    their blocks), so a block hidden behind others has fewer pixels or none. The renderer is
    left in colour mode. Same ``renderer`` and thread rules as :func:`render_rgb`.
    """
    renderer.enable_segmentation_rendering()
    try:
        renderer.update_scene(sim.data, camera=camera)
        seg = np.asarray(renderer.render())
    finally:
        renderer.disable_segmentation_rendering()
    objid, objtype = seg[..., 0], seg[..., 1]
    lookup = _block_lookup(sim.model, sim.n_blocks)
    out = np.full(objid.shape, BACKGROUND, dtype=np.int32)
    is_geom = (objtype == int(mujoco.mjtObj.mjOBJ_GEOM)) & (objid >= 0) & (objid < len(lookup))
    out[is_geom] = lookup[objid[is_geom]]
    return out


class EmulatedRig:
    """The MuJoCo tower as a :class:`~jenga_core.robot.interface.Robot` (see the module docstring).

    ``connect()`` builds and settles the tower from ``config.seed`` (the first time; a
    reconnect keeps the tower as it stands), makes the renderer and takes a first sensor
    reading. ``send(motion)`` sets the fingertip servo target and steps the physics for the
    motion's duration (whole 2 ms steps, at least one), reading the sensors every step, paced
    to the wall clock with ``config.real_time``; targets outside the workspace box are refused.
    ``stop()`` latches the emergency stop: the fingertip holds where it is (the servo target is
    set to its present position, no motion is applied any more) and ``send``/``observe`` raise
    :class:`EmergencyStop` until ``reset()`` or a reconnect. ``reset(seed)`` gives a fresh
    tower: the settled tower again for the same seed (restored, fast), a new one otherwise.
    """

    def __init__(self, config: EmulatedRigConfig | None = None) -> None:
        self.config = config or EmulatedRigConfig()
        self._seed = self.config.seed
        self._sim: TowerSim | None = None
        self._rest: Snapshot | None = None
        self._sensors: NoisySensors | None = None
        self._reading: Observation | None = None
        self._renderer: mujoco.Renderer | None = None
        self._owner: int | None = None
        self._stopped = threading.Event()
        self._stop_time: float | None = None

    # -- schemas ------------------------------------------------------------------------
    @classmethod
    def observation_features(cls, config: EmulatedRigConfig | None = None) -> tuple[Feature, ...]:
        """The observation schema of a rig built with ``config`` (default: the standard
        640x480 rig); no rig needs to exist."""
        config = config or EmulatedRigConfig()
        return observation_schema(config.height, config.width)

    @classmethod
    def action_features(cls) -> tuple[Feature, ...]:
        return ACTION_FEATURES

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(resettable=True, ground_truth=True, real_time=self.config.real_time)

    # -- connection ---------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._renderer is not None

    def connect(self) -> None:
        if self.is_connected:
            raise RobotError("the EmulatedRig is already connected; disconnect() first")
        self._stopped.clear()
        self._stop_time = None
        if self._sim is None:
            self._build(self._seed)
        sim = self._simulation()
        self._renderer = self._make_renderer(sim)
        self._owner = threading.get_ident()
        self._hold()

    def disconnect(self) -> None:
        if self._renderer is None:
            return
        renderer = self._connected_renderer("disconnect")
        self._renderer = None
        self._owner = None
        renderer.close()

    @property
    def sim(self) -> TowerSim:
        """The simulation itself: emulator-only, for the server's viewers and for tests. Acting
        through it bypasses the interface (and its emergency stop); robots have no such thing."""
        return self._simulation()

    # -- sensing and acting --------------------------------------------------------------
    def observe(self, *, image: bool = True) -> RobotObservation:
        """The latest sensor reading (filtered force, noisy fingertip position, simulated time)
        and, with ``image``, the camera image of the tower now."""
        renderer = self._ready("observe")
        reading = self._latest()
        picture = render_rgb(renderer, self._simulation(), self.config.camera) if image else None
        return RobotObservation(
            image=picture, force=reading.force, finger_position=reading.finger_position, time=reading.time
        )

    def send(self, motion: Motion) -> None:
        self._ready("send")
        low, high = np.array(self.config.workspace_low), np.array(self.config.workspace_high)
        if np.any(motion.target < low) or np.any(motion.target > high):
            raise RobotError(
                f"motion target {motion.target.tolist()} m is outside the rig's workspace "
                f"{self.config.workspace_low} to {self.config.workspace_high}"
            )
        sim = self._simulation()
        sensors = self._noisy_sensors()
        dt = sim.physics.timestep
        steps = max(1, round(motion.duration / dt))
        pace = self.config.real_time
        sim.set_finger_target(motion.target)
        wall0 = time.perf_counter()
        with sim.in_motion():
            for k in range(1, steps + 1):
                if self._stopped.is_set():
                    self._hold()
                    raise self._stop_error("send")
                sim.step()
                self._reading = sensors.read()
                if pace:
                    wait = wall0 + k * dt - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)

    def stop(self) -> None:
        """Emergency stop: latch now (safe from any thread, never raises). From the owning
        thread the fingertip holds at once; from another, a motion in progress holds and ends
        at its next physics step (nothing moves the simulation but motions)."""
        if not self._stopped.is_set():
            self._stop_time = self._sim.time if self._sim is not None else None
            self._stopped.set()
        if self._sim is not None and self.is_connected and threading.get_ident() == self._owner:
            self._hold()

    def reset(self, seed: int | None = None) -> None:
        """A fresh settled tower from ``seed`` (default: the present tower's seed), fresh sensor
        noise (from ``config.noise_seed``, or the seed), and a cleared emergency stop."""
        renderer = self._connected_renderer("reset")
        seed = self._seed if seed is None else seed
        if seed == self._seed and self._rest is not None:
            sim = self._simulation()
            sim.restore(self._rest)
            self._sensors = self._make_sensors(sim, seed)
        else:
            self._renderer = None
            renderer.close()
            self._build(seed)
            self._renderer = self._make_renderer(self._simulation())
        self._stopped.clear()
        self._stop_time = None
        self._hold()

    # -- ground truth (scoring only) ------------------------------------------------------
    def truth(self, *, segmentation: bool = True) -> GroundTruth:
        """The exact state now: block poses, the fingertip, the unfiltered force and, with
        ``segmentation``, the block index of every pixel of the camera image (see
        :func:`render_segmentation`). For scoring and training data; acting on it is cheating.
        Works while emergency-stopped."""
        renderer = self._connected_renderer("truth")
        sim = self._simulation()
        exact = ground_truth(sim)
        seg = render_segmentation(renderer, sim, self.config.camera) if segmentation else None
        return GroundTruth(
            block_positions=exact.block_positions,
            block_quaternions=sim.block_quaternions(),
            block_yaws=exact.block_yaws,
            finger_position=exact.finger_position,
            force=exact.force,
            time=exact.time,
            segmentation=seg,
        )

    # -- internals ------------------------------------------------------------------------
    def _simulation(self) -> TowerSim:
        if self._sim is None:
            raise NotConnectedError("the EmulatedRig has no tower yet: connect() first")
        return self._sim

    def _noisy_sensors(self) -> NoisySensors:
        if self._sensors is None:
            raise NotConnectedError("the EmulatedRig has no sensors yet: connect() first")
        return self._sensors

    def _latest(self) -> Observation:
        if self._reading is None:
            raise NotConnectedError("the EmulatedRig has taken no reading yet: connect() first")
        return self._reading

    def _build(self, seed: int) -> None:
        sim = TowerSim(TowerSpec.sample(seed), settle_time=self.config.settle_time)
        self._sim, self._seed, self._rest = sim, seed, sim.snapshot()
        self._sensors = self._make_sensors(sim, seed)

    def _make_sensors(self, sim: TowerSim, seed: int) -> NoisySensors:
        noise_seed = seed if self.config.noise_seed is None else self.config.noise_seed
        sensors = NoisySensors(sim, self.config.noise, np.random.default_rng(noise_seed))
        self._reading = sensors.read()
        return sensors

    def _make_renderer(self, sim: TowerSim) -> mujoco.Renderer:
        try:
            renderer = mujoco.Renderer(sim.model, height=self.config.height, width=self.config.width)
        except Exception as err:
            raise RobotError(
                "the EmulatedRig cannot make an offscreen renderer; MuJoCo's GL back end is chosen "
                f"by MUJOCO_GL (egl or osmesa), set before mujoco is first imported: {err}"
            ) from err
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.config.shadows
        return renderer

    def _hold(self) -> None:
        """Stop applying motion: the servo target becomes the fingertip's present position."""
        sim = self._simulation()
        sim.set_finger_target(sim.finger_position())

    def _check_owner(self, what: str) -> None:
        if threading.get_ident() != self._owner:
            raise RobotError(
                f"EmulatedRig.{what}() called from a thread that does not own the rig: only the thread "
                "that connected it may observe, send, reset or disconnect (stop() is safe from any thread)"
            )

    def _connected_renderer(self, what: str) -> mujoco.Renderer:
        """The renderer, once connected and called from the owning thread."""
        if self._renderer is None:
            raise NotConnectedError(f"the EmulatedRig is not connected: call connect() before {what}()")
        self._check_owner(what)
        return self._renderer

    def _ready(self, what: str) -> mujoco.Renderer:
        """As :meth:`_connected_renderer`, and not emergency-stopped."""
        renderer = self._connected_renderer(what)
        if self._stopped.is_set():
            self._hold()
            raise self._stop_error(what)
        return renderer

    def _stop_error(self, what: str) -> EmergencyStop:
        when = f" at t = {self._stop_time:.3f} s" if self._stop_time is not None else ""
        return EmergencyStop(
            f"the EmulatedRig is emergency-stopped{when}: {what}() refused; reset() or reconnect to go on"
        )
