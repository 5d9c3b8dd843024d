"""The emulated rig: the MuJoCo tower behind the robot interface, as the real rig would be.

:class:`EmulatedRig` owns a :class:`~jenga_core.sim.tower.TowerSim` built from a seed, renders
the paper's camera (``rig``: 640x480 RGB) offscreen with one persistent ``mujoco.Renderer``,
and senses through :class:`~jenga_core.sim.sensing.NoisySensors`: white force noise through a
first-order low-pass filter, and noise on the fingertip position it reports. The sensors run
at the physics rate (every step of a motion), as a real force/torque sensor streams; an
observation is the latest reading. Its ground truth (:meth:`EmulatedRig.truth`: exact block
poses and the instance segmentation of the camera image) is kept apart, for scoring and
training data only.

Its own motion is not exact either: each commanded target is executed with a tracking error
(:attr:`EmulatedRigConfig.motion_sd`, a Gauss-Markov offset redrawn every motion from its own
seeded generator), so the fingertip goes where the arm takes it, not where it was told; the
reported fingertip position adds the sensor's own noise to where it really is. It also has a
gripper (:meth:`EmulatedRig.extract_place`, the :class:`~jenga_core.robot.interface.Manipulator`
protocol: the simulation's own extract/place primitive) and knows its set-up
(:meth:`EmulatedRig.calibration`, :class:`~jenga_core.robot.interface.Calibrated`) and names its
force filter (:meth:`EmulatedRig.force_filter_cutoff`).

:func:`render_rgb` and :func:`render_segmentation` are the renderer-level functions it uses,
public for building perception training data from any camera pose.

Threads: the thread that calls :meth:`EmulatedRig.connect` owns the rig (the renderer's GL
context and the simulation are not thread-safe): ``observe``, ``send``, ``reset``, ``truth``
and ``disconnect`` must come from it. ``stop`` may come from any thread.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from jenga_core.perception.camera import Camera
from jenga_core.primitives.extract import ExtractConfig, TopLayout, extract_place
from jenga_core.primitives.records import ExtractionRecord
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
    RigCalibration,
    RobotError,
    RobotObservation,
    observation_schema,
)
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.sensing import NoiseConfig, NoisySensors, Observation, ground_truth
from jenga_core.sim.settle import SettleConfig
from jenga_core.sim.tower import Snapshot, TowerSim

BACKGROUND = -1
"""Segmentation label of every pixel that shows no block (table, probe, sky)."""
MOTION_STREAM = 1
"""The stream of the tower's seed the motion error draws (unless ``motion_seed`` is given):
the number ``TowerStream.EXPLORATION`` also has, kept so emulated runs replay as recorded
(jenga_core/DECISIONS.md, "random streams")."""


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
    motion_sd: float = 5e-5
    """Tracking error of the arm's own motion, metres: each motion's target is executed offset by
    a Gaussian vector of this standard deviation per axis (0: exact). 50 micrometres is between
    ABB's position repeatability of the IRB 120 (0.01 mm, its product specification: the same
    point reached again) and the dynamic path errors measured on an ABB IRB 1600 (up to about
    0.25 mm along a circle at 700 mm/s; Slamani, Nubiola and Bonev, Industrial Robot 39(1), 2012),
    for the slow moves of a push (80 mm/s). A constant calibration offset (absolute accuracy,
    tenths of a millimetre) is left out: the camera and the arm would see the same world."""
    motion_correlation_time: float = 0.05
    """Correlation time of that offset, s: a first-order Gauss-Markov process, ``e <- a e +
    sqrt(1 - a^2) motion_sd n`` with ``a = exp(-duration / motion_correlation_time)`` a motion
    (a real arm's path error is smooth, not white); 0 draws it afresh every motion."""
    motion_seed: int | None = None
    """Seed of the motion error's own generator; None derives one from ``seed`` (a stream apart
    from the sensor noise's)."""
    extract: ExtractConfig = field(default_factory=lambda: ExtractConfig(settle=SettleConfig()))
    """The gripper's extract/place primitive (its trigger is the game's, not read here); the
    placement is judged once the tower has settled, as a sim session's game judges it."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.motion_sd) and self.motion_sd >= 0):
            raise ValueError(f"EmulatedRigConfig.motion_sd must be >= 0 m, got {self.motion_sd}")
        if not (np.isfinite(self.motion_correlation_time) and self.motion_correlation_time >= 0):
            raise ValueError(
                f"EmulatedRigConfig.motion_correlation_time must be >= 0 s, got {self.motion_correlation_time}"
            )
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
    reading. ``send(motion)`` sets the fingertip servo target (the motion's target plus the
    arm's tracking error, ``config.motion_sd``) and steps the physics for the motion's duration
    (whole 2 ms steps, at least one), reading the sensors every step, paced to the wall clock
    with ``config.real_time``; targets outside the workspace box are refused.
    ``extract_place(block, slot)`` runs the simulation's extract/place primitive into the slot
    asked for; ``calibration()`` describes the tower, the camera and the fingertip.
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
        self._layout: TopLayout | None = None
        self._motion_rng = np.random.default_rng(0)
        self._motion_error: np.ndarray | None = None
        self._place_rng = np.random.default_rng(0)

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
        sim.set_finger_target(motion.target + self._tracking_error(steps * dt))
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

    # -- gripper and set-up ---------------------------------------------------------------
    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        """Extract ``block`` (pushed out along its axis) and place it in ``slot`` on top: the
        simulation's own extract/place primitive (:func:`~jenga_core.primitives.extract.extract_place`,
        with ``config.extract``), shown only ``slot`` as free. The rig keeps its own record of the
        placed blocks (cleared by ``reset``). An emergency stop ends it at the next physics step,
        the gripper holding the block where it is. The fingertip holds where it was."""
        self._ready("extract_place")
        sim, layout = self._simulation(), self._top_layout()
        free = layout.free_slots()
        if tuple(slot) not in free:
            raise RobotError(f"slot {tuple(slot)} is not free on top of the tower; the free slots are {free}")
        slot = (int(slot[0]), int(slot[1]))
        shown = TopLayout(layout.first_layer, {**layout.occupied, **{s: -1 for s in free if s != slot}})
        unwatch = sim.watch(self._step_watcher("extract_place"))
        try:
            record = extract_place(sim, block, shown, self._place_rng, self.config.extract)
        except EmergencyStop:
            self._hold()
            raise
        finally:
            unwatch()
        if shown.occupied.get(slot) == block.index:
            layout.occupied[slot] = block.index
        self._reading = self._noisy_sensors().read()
        return record

    def force_filter_cutoff(self) -> float:
        """The cut-off (Hz) of the first-order low-pass filter on ``observe()``'s force
        (``config.noise.force_cutoff``; 0: unfiltered): the
        :class:`~jenga_core.robot.interface.FilteredForceSensor` protocol, so the game's force limit can undo
        the filter's lag. Needs no connection."""
        return float(self.config.noise.force_cutoff)

    def calibration(self) -> RigCalibration:
        """The tower standing now (its spec), the camera of ``observe``'s images and the fingertip."""
        self._connected_renderer("calibration")
        sim = self._simulation()
        return RigCalibration(
            spec=sim.spec,
            camera=Camera.from_sim(sim, self.config.camera, self.config.width, self.config.height),
            finger_radius=sim.finger.radius,
            park=np.asarray(sim.finger.park, dtype=float),
        )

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
        """Fresh sensor noise, motion error and gripper record for the tower of ``seed``."""
        noise_seed = seed if self.config.noise_seed is None else self.config.noise_seed
        sensors = NoisySensors(sim, self.config.noise, np.random.default_rng(noise_seed))
        self._reading = sensors.read()
        motion_seed = self.config.motion_seed
        self._motion_rng = np.random.default_rng(
            np.random.SeedSequence([seed, MOTION_STREAM]) if motion_seed is None else motion_seed
        )
        self._motion_error = None
        self._layout = TopLayout(first_layer=sim.spec.layers)
        return sensors

    def _tracking_error(self, duration: float) -> np.ndarray:
        """The arm's tracking error (3,) metres for a motion of ``duration`` seconds (see
        ``EmulatedRigConfig.motion_sd``): a Gauss-Markov step from the previous motion's."""
        sd, tau = self.config.motion_sd, self.config.motion_correlation_time
        if sd == 0:
            return np.zeros(3)
        fresh = self._motion_rng.normal(0.0, sd, 3)
        if self._motion_error is None or tau == 0:
            error = fresh
        else:
            a = float(np.exp(-duration / tau))
            error = a * self._motion_error + np.sqrt(1.0 - a * a) * fresh
        self._motion_error = error
        return error

    def _top_layout(self) -> TopLayout:
        if self._layout is None:
            raise NotConnectedError("the EmulatedRig has no tower yet: connect() first")
        return self._layout

    def _step_watcher(self, what: str) -> Callable[[TowerSim], None]:
        """A physics-step watcher for primitives the rig runs whole (extract/place): it raises
        :class:`EmergencyStop` at the first step after a stop, and paces to the wall clock with
        ``config.real_time``."""
        wall0, t0 = time.perf_counter(), self._simulation().time

        def watcher(sim: TowerSim) -> None:
            if self._stopped.is_set():
                raise self._stop_error(what)
            if self.config.real_time:
                wait = wall0 + (sim.time - t0) - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)

        return watcher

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
