"""Play from estimated state: what the emulated rig's controller sees of each push, the way the
real robot would see it, and the observation noise the inference should assume for it.

:class:`PerceivedState` is a :class:`~jenga_core.control.hma.StateObserver` for games on a
:class:`~jenga_core.sim.tower.TowerSim` (the emulated rig's tower). For each sample of a push it
estimates the state ``s_t = (q_x, q_y, q_z, q_theta, f_x, f_y, p, J_x, J_y)`` (records.STATE_FIELDS,
push frame, metres, radians, newtons):

- ``q`` from the camera: the rig camera (640x480) is rendered with one persistent
  ``mujoco.Renderer`` per tower, segmented (any :class:`~jenga_core.perception.segment.Segmenter`,
  or MuJoCo's exact instance masks when none is given: the upper bound of perception), and the
  pushed block tracked by a :class:`~jenga_core.perception.tracker.PushTracker`; the estimate at
  step t is the end of the Viterbi path over the push's frames so far (online, smoothed by the
  HMM). The tracked layer-frame pose goes to the world through the block's nominal slot and then to
  the push frame. The tracker is planar: ``q_z`` is the slot's nominal height. This camera part
  is :class:`~jenga_core.robot.estimator.BlockEstimator`, fed here with frames rendered from the
  simulation; :func:`~jenga_core.robot.game.play_robot_game` feeds it a driver's images instead.
- ``f`` from the wrist force sensor: the true in-plane force at the sample plus white noise of
  ``NoiseConfig.force_sd`` through the first-order low-pass filter of
  :class:`~jenga_core.sim.sensing.NoisySensors` (same formula, same cut-off), read once a sample.
  (NoisySensors itself reads the live simulation, which has already retracted when the state
  after a push's last sample is asked for; the filter here is fed the force recorded at that
  sample instead.)
- ``p`` is *not* estimated from the images: it keeps the sensing layer's noise model
  (:func:`~jenga_core.inference.belief.observation_noise`: the true perturbation plus Gaussian noise
  of ``position_sd / sqrt(n_blocks - 1)``).
- ``J`` from the robot's own pose (forward kinematics): the true fingertip position plus Gaussian
  noise of ``NoiseConfig.finger_sd``.

The push frame is the push primitive's own (taken from the block's pose when the push begins, as
the primitive aims the probe with it). Blocks whose push ended extractable are taken as gone from
their slots for the later pushes of the game (the robot knows what it took out).

:func:`measured_observation_std` and :class:`MeasuredInferenceConfig` turn measured estimate errors
into the inference's observation noise; :func:`measure_perception` measures them on real pushes;
:func:`compare_sessions` plays HMA games on the same towers from the true state (the sim session)
and from the perceived state (the emulated rig).

Threads: a :class:`PerceivedState` owns an OpenGL context once attached; use it on one thread.
Rendering needs ``MUJOCO_GL`` (egl or osmesa) set before mujoco is first imported.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from jenga_core.control.hma import HMAConfig, HMAController
from jenga_core.game.play import GameRecord, PlayConfig, play_game
from jenga_core.inference.belief import InferenceConfig
from jenga_core.inference.exact import ExactInference
from jenga_core.models.protocol import DynamicsModel
from jenga_core.perception.camera import Camera
from jenga_core.perception.segment import Segmenter
from jenga_core.perception.tracker import Fingertip, PushTracker, TrackerConfig
from jenga_core.primitives.push import ConstantPush, PushConfig, PushFrame, PushObservation, PushPolicy, push
from jenga_core.primitives.records import (
    BATCH_NDIM,
    STATE_DIM,
    STATE_F,
    STATE_FIELDS,
    STATE_J,
    STATE_Q,
    PushEnd,
    PushRecord,
    StateIndex,
)
from jenga_core.robot.emulated import render_rgb, render_segmentation
from jenga_core.robot.estimator import BlockEstimator
from jenga_core.sim.blocks import BlockId, Position
from jenga_core.sim.sensing import NoiseConfig
from jenga_core.sim.tower import TowerSim


@dataclass(frozen=True)
class PerceivedConfig:
    """How :class:`PerceivedState` senses (SI units; images in pixels)."""

    noise: NoiseConfig = field(default_factory=NoiseConfig)
    """Force noise and filter (``force_sd``, ``force_cutoff``), robot pose noise (``finger_sd``) and,
    for the perturbation's noise model only, ``position_sd``."""
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    seed: int = 0
    """Seed of the sensor noise."""
    camera: str = "rig"
    width: int = 640
    height: int = 480
    shadows: bool = False
    """Render shadows (as ``EmulatedRigConfig.shadows``: about six times the cost of a frame)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"PerceivedConfig image size must be positive, got {self.width}x{self.height}")


@dataclass(frozen=True, eq=False)
class PerceivedSample:
    """One estimate next to the truth: ``truth`` and ``estimate`` (9,) (STATE_FIELDS, push frame, SI),
    ``seconds`` the perception time of the sample (render, segment, track)."""

    block: BlockId
    step: int
    truth: np.ndarray
    estimate: np.ndarray
    seconds: float


class FilteredForce:
    """The wrist force sensor read once a sample: white noise of ``force_sd`` on each component, then
    the first-order low-pass filter of :class:`~jenga_core.sim.sensing.NoisySensors`:
    ``y += alpha (x - y)``, ``alpha = dt / (dt + 1 / (2 pi force_cutoff))`` (``force_cutoff = 0``: no
    filter); the first reading starts the filter."""

    def __init__(self, noise: NoiseConfig, rng: np.random.Generator) -> None:
        self.noise = noise
        self.rng = rng
        self._y: np.ndarray | None = None
        self._time = 0.0

    def reset(self) -> None:
        self._y = None

    def read(self, force: np.ndarray, t: float) -> np.ndarray:
        """The filtered reading (n,) newtons of the true force ``force`` (n,) newtons at time ``t`` s."""
        x = np.asarray(force, dtype=float) + self.rng.normal(0.0, self.noise.force_sd, np.shape(force))
        if self._y is None or self.noise.force_cutoff == 0 or self._y.shape != x.shape:
            y = x
        else:
            dt = max(t - self._time, 1e-9)
            alpha = dt / (dt + 1.0 / (2.0 * np.pi * self.noise.force_cutoff))
            y = self._y + alpha * (x - self._y)
        self._y, self._time = y, t
        return np.asarray(y.copy())


class PerceivedState:
    """Estimates the pushed block's state from the rig camera and the robot's sensors (see the
    module docstring): a :class:`~jenga_core.control.hma.StateObserver`.

    ``segmenter``: any :class:`Segmenter` of the 280x280 patch, or None for MuJoCo's exact instance
    masks. :meth:`attach` it to each new tower before its first push (``play_game(..., watch=
    observer.attach)``); :meth:`close` releases the renderer. ``samples`` logs every estimate with
    the truth beside it (for measuring, never used for estimating); ``last_labels`` is the last
    frame's patch labels (280, 280) int and ``tracker`` the present push's tracker (for overlays).
    The camera part is a :class:`~jenga_core.robot.estimator.BlockEstimator` (``estimator``) fed
    with the frames rendered here; a robot session feeds the same core with its driver's images.
    """

    def __init__(self, segmenter: Segmenter | None = None, config: PerceivedConfig | None = None) -> None:
        self.segmenter = segmenter
        self.config = config or PerceivedConfig()
        self.rng = np.random.default_rng(self.config.seed)
        self.force = FilteredForce(self.config.noise, self.rng)
        self.samples: list[PerceivedSample] = []
        self.estimator: BlockEstimator | None = None
        self._sim: TowerSim | None = None
        self._renderer: mujoco.Renderer | None = None
        self._block: BlockId | None = None
        self._p_std = 0.0
        self._finger_sd = self.config.noise.finger_sd
        self._finger_radius = 0.0

    @property
    def tracker(self) -> PushTracker | None:
        """The present push's tracker, or None before the first push on a tower."""
        return self.estimator.tracker if self.estimator is not None else None

    @property
    def last_labels(self) -> np.ndarray | None:
        """The last frame's patch labels (280, 280) int, or None."""
        return self.estimator.last_labels if self.estimator is not None else None

    # -- lifecycle ---------------------------------------------------------------------
    def attach(self, sim: TowerSim) -> None:
        """Watch a new tower: a renderer for its model, its camera and nominal layout, fresh sensors."""
        self.close()
        renderer = mujoco.Renderer(sim.model, height=self.config.height, width=self.config.width)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.config.shadows
        self._renderer = renderer
        self._sim = sim
        camera = Camera.from_sim(sim, self.config.camera, self.config.width, self.config.height)
        self.estimator = BlockEstimator(camera, sim.spec, self.segmenter, self.config.tracker)
        self._p_std = self.config.noise.position_sd / np.sqrt(max(sim.n_blocks - 1, 1))
        self._finger_radius = sim.finger.radius
        self.force.reset()

    def close(self) -> None:
        """Release the renderer (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None

    def __enter__(self) -> PerceivedState:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- StateObserver -----------------------------------------------------------------
    def begin_push(self, block: BlockId) -> None:
        sim = self._attached()
        pose = sim.block_pose(block)
        self._block = block
        self._estimator().begin_push(block, PushFrame(np.array([pose.position[0], pose.position[1], 0.0]), pose.yaw))

    def observe(self, obs: PushObservation) -> np.ndarray:
        sim = self._attached()
        if obs.block != self._block:
            raise ValueError(f"observe({obs.block}) during the push of {self._block}: call begin_push first")
        return self._estimate(obs.step, obs.state, sim.time)

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        """The estimate after the push's last sample: the camera now (the block where the push left
        it), the force and pose recorded at that sample. Marks an extractable block as gone."""
        block = BlockId(record.layer, Position(record.position))
        out = None
        if record.samples and block == self._block:
            last, seen = record.samples[-1], self.samples[-1] if self.samples else None
            if seen is not None and seen.block == block and seen.step == len(record.samples):
                out = seen.estimate.copy()  # a retraction: that state was observed already
            else:
                out = self._estimate(len(record.samples), last.next_state, last.time)
        if record.end == PushEnd.EXTRACTABLE:
            self._estimator().gone(block)
        return out

    # -- estimating --------------------------------------------------------------------
    def _estimate(self, step: int, truth: np.ndarray, t: float) -> np.ndarray:
        truth = np.asarray(truth, dtype=float).reshape(STATE_DIM)
        est = np.empty(STATE_DIM)
        est[STATE_F] = self.force.read(truth[STATE_F], t)
        est[StateIndex.P] = truth[StateIndex.P] + self.rng.normal(0.0, self._p_std)
        est[STATE_J] = truth[STATE_J] + self.rng.normal(0.0, self._finger_sd, 2)
        # the tracker holds the block against the fingertip where the robot measures it (J, not
        # the live simulation: after a push's last sample the probe has already retracted)
        frame = self._estimator().frame
        assert frame is not None  # begin_push set it
        fingertip = (frame.to_world(np.array([est[STATE_J][0], est[STATE_J][1], 0.0])), self._finger_radius)
        t0 = time.perf_counter()
        est[STATE_Q] = self._see(fingertip)
        seconds = time.perf_counter() - t0
        assert self._block is not None
        self.samples.append(PerceivedSample(self._block, step, truth, est, seconds))
        return est

    def _see(self, fingertip: Fingertip) -> np.ndarray:
        """Render, segment and track: the block's ``(q_x, q_y, q_z, q_theta)`` (4,) in the push frame."""
        sim, renderer, estimator = self._attached(), self._renderer, self._estimator()
        assert renderer is not None  # _attached checked it
        if self.segmenter is None:
            return estimator.see_segmentation(render_segmentation(renderer, sim, self.config.camera), fingertip)
        return estimator.see_image(render_rgb(renderer, sim, self.config.camera), fingertip)

    def _attached(self) -> TowerSim:
        if self._sim is None or self._renderer is None:
            raise ValueError("PerceivedState is not attached to a tower: call attach(sim) first")
        return self._sim

    def _estimator(self) -> BlockEstimator:
        if self.estimator is None:
            raise ValueError("PerceivedState is not attached to a tower: call attach(sim) first")
        return self.estimator

    # -- measuring ---------------------------------------------------------------------
    def errors(self) -> np.ndarray:
        """``estimate - truth`` of every logged sample, (n, 9), STATE_FIELDS order, SI units."""
        if not self.samples:
            return np.zeros((0, STATE_DIM))
        return np.array([s.estimate - s.truth for s in self.samples])


# -- observation noise from measured errors ----------------------------------------------
def measured_observation_std(errors: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Observation noise std (9,) from measured estimate errors (n, 9) (estimate - truth,
    STATE_FIELDS order, SI units): the root mean square per field, so a bias (the force filter's
    lag, a tracking offset) counts as noise too; floored at ``floor``."""
    e = np.asarray(errors, dtype=float)
    if e.ndim != BATCH_NDIM or e.shape[1] != STATE_DIM or len(e) == 0:
        raise ValueError(f"errors must have shape (n >= 1, {STATE_DIM}), got {e.shape}")
    if not np.isfinite(e).all():
        raise ValueError("errors must be finite")
    return np.maximum(np.sqrt(np.mean(e * e, axis=0)), floor)


@dataclass(frozen=True)
class MeasuredInferenceConfig(InferenceConfig):
    """An :class:`InferenceConfig` whose observation noise is given per field (``std``, 9 numbers,
    STATE_FIELDS order, SI units) instead of derived from ``noise``: set from measured errors."""

    std: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.std) != STATE_DIM:
            raise ValueError(f"MeasuredInferenceConfig.std needs {STATE_DIM} numbers ({STATE_FIELDS}), got {self.std}")
        if not all(np.isfinite(s) and s > 0 for s in self.std):
            raise ValueError(f"MeasuredInferenceConfig.std must be finite and > 0, got {self.std}")

    def observation_std(self) -> np.ndarray:
        return np.maximum(np.array(self.std, dtype=float), self.min_std)


def measured_inference_config(errors: np.ndarray, base: InferenceConfig | None = None) -> MeasuredInferenceConfig:
    """The inference model of ``base`` (default :class:`InferenceConfig`) with its observation noise
    set from measured errors (n, 9) by :func:`measured_observation_std`."""
    base = base or InferenceConfig()
    std = measured_observation_std(errors, base.min_std)
    return MeasuredInferenceConfig(
        window=base.window,
        concentration=base.concentration,
        noise=base.noise,
        min_std=base.min_std,
        std=tuple(float(s) for s in std),
    )


# -- observed pushes ---------------------------------------------------------------------
@dataclass
class _Observing:
    """A push policy that lets an observer see each state before ``policy`` acts on the truth."""

    policy: PushPolicy
    observer: PerceivedState
    seen: list[np.ndarray] = field(default_factory=list)

    def start(self, block: BlockId) -> float:
        self.seen = []
        self.observer.begin_push(block)
        return self.policy.start(block)

    def act(self, obs: PushObservation) -> np.ndarray:
        self.seen.append(self.observer.observe(obs))
        return self.policy.act(obs)


@dataclass(frozen=True, eq=False)
class ObservedPush:
    """One push seen by an observer: its ``record``, the true states (T + 1, 9) ``s_0 .. s_T`` and the
    observer's estimates of them ``observed`` (T + 1, 9); actions ``record.actions()`` (T, 3)."""

    record: PushRecord
    truth: np.ndarray
    observed: np.ndarray


def observed_push(
    sim: TowerSim,
    block: BlockId,
    observer: PerceivedState,
    policy: PushPolicy | None = None,
    config: PushConfig | None = None,
    *,
    goal_displacement: float | None = None,
    extract_displacement: float | None = None,
) -> ObservedPush:
    """Push ``block`` on ``sim`` (which ``observer`` is attached to) with ``policy`` (default straight at
    the face centre) acting on the true states, the observer estimating every state on the way."""
    watching = _Observing(policy or ConstantPush(), observer)
    record = push(
        sim,
        block,
        watching,
        config,
        goal_displacement=goal_displacement,
        extract_displacement=extract_displacement,
    )
    final = observer.end_push(record)
    if not record.samples or final is None:
        raise ValueError(f"the push of {block} has no samples ({record.end})")
    truth = np.vstack([record.states(), record.samples[-1].next_state[None, :]])
    return ObservedPush(record, truth, np.vstack([*watching.seen, final]))


@dataclass(frozen=True)
class PerceptionErrors:
    """Per-field error of the perceived state against the truth on real pushes.

    ``median_abs`` and ``rms`` (9,) STATE_FIELDS order, SI units; ``errors`` (n, 9) every sample's
    estimate - truth; ``ms_per_sample`` the median perception time a sample (render, segment,
    track), milliseconds; ``blocks`` the pushed blocks.
    """

    median_abs: np.ndarray
    rms: np.ndarray
    errors: np.ndarray
    ms_per_sample: float
    blocks: tuple[str, ...]

    def table(self) -> str:
        """A plain-text table: field, median |error| and RMS (mm, degrees, N as fits the field)."""
        lines = [f"{'field':8} {'median |e|':>12} {'rms':>10}  unit"]
        for k, name in enumerate(STATE_FIELDS):
            scale, unit = (
                (np.degrees(1.0), "deg") if name == "q_theta" else (1.0, "N") if name[0] == "f" else (1e3, "mm")
            )
            lines.append(f"{name:8} {scale * self.median_abs[k]:12.4f} {scale * self.rms[k]:10.4f}  {unit}")
        lines.append(f"perception {self.ms_per_sample:.1f} ms a sample")
        return "\n".join(lines)


def measure_perception(
    sim: TowerSim,
    blocks: Sequence[BlockId],
    segmenter: Segmenter | None = None,
    config: PerceivedConfig | None = None,
    *,
    steps: int = 30,
    push_config: PushConfig | None = None,
) -> PerceptionErrors:
    """Push each of ``blocks`` straight at its face centre for up to ``steps`` samples (the tower
    restored before each and after), estimating every state with a :class:`PerceivedState`, and
    measure the error of the estimates against the truth."""
    push_config = replace(push_config or PushConfig(), max_travel=steps * (push_config or PushConfig()).step_length)
    rest = sim.snapshot()
    with PerceivedState(segmenter, config) as observer:
        observer.attach(sim)
        for block in blocks:
            sim.restore(rest)
            observer.force.reset()
            observed_push(sim, block, observer, config=push_config)
        sim.restore(rest)
        errors = observer.errors()
        seconds = [s.seconds for s in observer.samples]
    return PerceptionErrors(
        median_abs=np.median(np.abs(errors), axis=0),
        rms=np.sqrt(np.mean(errors * errors, axis=0)),
        errors=errors,
        ms_per_sample=1000.0 * float(np.median(seconds)),
        blocks=tuple(str(b) for b in blocks),
    )


# -- HMA in the emulated rig against the sim session ---------------------------------------
def hma_controller(
    dynamics: DynamicsModel,
    seed: int,
    config: HMAConfig | None = None,
    inference: InferenceConfig | None = None,
    observer: PerceivedState | None = None,
) -> HMAController:
    """An HMA controller of one game, its MPC stream drawn from ``seed`` as
    ``jenga_core.experiments.players.controller_for`` draws it; without ``observer`` it sees the true
    state (the sim session), with one the perceived state (the emulated rig)."""
    config = config or HMAConfig()
    _, mpc_seed = np.random.SeedSequence(seed).spawn(2)
    cfg = replace(config, mpc=replace(config.mpc, seed=int(mpc_seed.generate_state(1)[0])))
    return HMAController(dynamics, ExactInference(dynamics, inference), cfg, observer=observer)


@dataclass(frozen=True)
class SessionComparison:
    """One tower played both ways: consecutive extractions (scored on the simulation, the ground
    truth) from the true state (``sim``) and from the perceived state (``rig``), and the games."""

    tower_seed: int
    sim_score: int
    rig_score: int
    sim_game: GameRecord
    rig_game: GameRecord
    rig_errors: np.ndarray
    """The rig game's estimate - truth of every sample (n, 9)."""

    @property
    def retractions(self) -> tuple[int, int]:
        """Pushes that the controller ended (sim, rig)."""

        def count(game: GameRecord) -> int:
            return sum(p.end == PushEnd.RETRACT for p in game.pushes)

        return count(self.sim_game), count(self.rig_game)


def compare_sessions(
    dynamics: DynamicsModel,
    tower_seeds: Sequence[int],
    *,
    play: PlayConfig | None = None,
    controller: HMAConfig | None = None,
    inference: InferenceConfig | None = None,
    segmenter: Segmenter | None = None,
    perceived: PerceivedConfig | None = None,
) -> list[SessionComparison]:
    """Play an HMA game on each tower twice: the sim session's way (the controller sees the true
    state, the default inference) and the emulated rig's (it sees a :class:`PerceivedState` with
    ``segmenter``, None for exact masks, and infers with ``inference``, e.g. a
    :func:`measured_inference_config`). Both are scored against the simulation."""
    play = play or PlayConfig()
    out: list[SessionComparison] = []
    for seed in tower_seeds:
        sim_game = play_game(seed, hma_controller(dynamics, seed, controller), play)
        with PerceivedState(segmenter, replace(perceived or PerceivedConfig(), seed=seed)) as observer:
            rig = hma_controller(dynamics, seed, controller, inference, observer)
            rig_game = play_game(seed, rig, play, watch=observer.attach)
            errors = observer.errors()
        out.append(SessionComparison(seed, sim_game.score, rig_game.score, sim_game, rig_game, errors))
    return out
