"""A game series: the HMA controller plays unseen towers, recorded with its beliefs.

How the controller sees the pushes (:attr:`PlayRequest.observation`): the true states (a sim
session), the true states plus Gaussian observation noise (``noise``), or the perceived state
(``perception``: a robot session that sees and feels). Perception builds, per game, a
:class:`~jenga_core.robot.perceived.PerceivedState` on the game's tower: the pushed block's pose
from the rig camera (segmented by the request's segmenter, tracked by template matching and
Viterbi), the force through the wrist sensor's noise and low-pass filter, the robot's own pose
with its noise; the inference then assumes the measured observation noise
(:data:`PERCEIVED_OBSERVATION_STD`). Games are scored on the simulation (the ground truth) either
way.

The perceived state's parts are :mod:`~jenga_core.experiments.observation`'s, the player and
model lookup :mod:`~jenga_core.experiments.players`'s and the series' statistics
:mod:`~jenga_core.experiments.summary`'s; this module holds the request and the games.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAConfig, HMAController
from jenga_core.experiments.explore import MAX_SEED, MAX_TOWERS
from jenga_core.experiments.games_recording import GamesRecorder, SampleCounter
from jenga_core.experiments.monitor import (
    Monitor,
    PushCounter,
    PushPhases,
    QuietMonitor,
    StepInfo,
    check_stop,
    run_in_order,
)
from jenga_core.experiments.observation import (
    PERCEIVED_OBSERVATION_STD,
    PERCEPTION_KEYS,
    CameraTap,
    CameraView,
    KeepingPatch,
    SegmenterName,
    segmenter_factory,
)
from jenga_core.experiments.players import Engine, Player, controller_for
from jenga_core.game.belief_choice import BeliefChoice, BeliefChoiceConfig
from jenga_core.game.choice import CHOICES, BlockChooser, Choice
from jenga_core.game.exploration import ExplorationConfig, RandomPushPolicy, tower_seeds
from jenga_core.game.movability import ProbeConfig, probe_tower
from jenga_core.game.oracle import ORACLE, OracleController
from jenga_core.game.play import GameController, GameRecord, PlayConfig, PolicyController, play_game
from jenga_core.game.tower_belief import FILE_NAME as BELIEF_FILE
from jenga_core.game.tower_belief import LayerPatterns
from jenga_core.inference.belief import InferenceConfig
from jenga_core.models.hma import HMAModel
from jenga_core.perception.segment import Segmenter
from jenga_core.primitives.push import PushObservation
from jenga_core.robot.estimator import BlockEstimator
from jenga_core.robot.game import RobotGameConfig, play_robot_game
from jenga_core.robot.interface import Robot, RobotError, RobotObservation
from jenga_core.robot.perceived import MeasuredInferenceConfig, PerceivedConfig, PerceivedState
from jenga_core.robot.registry import load_driver
from jenga_core.sim.blocks import TowerSpec
from jenga_core.sim.streams import TowerStream, tower_rng
from jenga_core.sim.tower import TowerSim
from jenga_core.store.schema import RunKind, SessionKind, StepKind
from jenga_core.store.store import StoreError, TrialStore

PLAY_SEED = 1000
"""Default seed of the test towers: apart from exploration's seeds (0, 1, ...)."""


@dataclass(frozen=True)
class PlayRequest:
    """Play ``towers`` new towers from ``seed`` with the model in ``model_dir``.

    ``noise``: the controller sees the true states plus Gaussian observation noise;
    ``perception``: it sees the perceived state instead (camera, filtered force, own pose; see the
    module docstring), segmented by ``segmenter`` (``segmenter_weights``: the SegNet file, needed
    for ``segnet``) and inferred with ``observation_std`` (9,) as the observation noise;
    ``driver``: the games are played through the robot driver of that name (``jenga.robots``
    entry points; :func:`~jenga_core.robot.game.play_robot_game`): every push is motions sent and
    observations read, the state estimated from the driver's camera (segmented by ``segmenter``),
    force and pose, inferred with ``observation_std``, and scored on the driver's ground truth;
    neither: the true states. ``inference``: the window engine or the HMM filter;
    ``expected_max``: probe each tower for its movable playable blocks first (the score's
    ceiling); ``workers``: games side by side.
    """

    model_dir: Path | None
    towers: int = 1
    seed: int = PLAY_SEED
    max_pushes: int | None = None
    noise: bool = False
    inference: Engine = "window"
    expected_max: bool = True
    workers: int = 1
    model_run: int | None = None
    controller: HMAConfig = field(default_factory=HMAConfig)
    perception: bool = False
    segmenter: SegmenterName = "classical"
    segmenter_weights: Path | None = None
    observation_std: tuple[float, ...] = PERCEIVED_OBSERVATION_STD
    driver: str | None = None
    robot_game: RobotGameConfig = field(default_factory=RobotGameConfig)
    """How games through a driver move (``motions_per_sample``, transfers) and sense."""
    player: Player = "hma"
    """Who plays: the HMA controller with the model in ``model_dir``; the oracle
    (:mod:`jenga_core.game.oracle`: perfect knowledge of the simulated tower); or the paper's
    base exploration policy (random contact locations and headings, never retracting by choice).
    The last two need no model (``model_dir`` None)."""
    oracle_ceiling: bool = False
    """Also let the oracle play each tower (not recorded): its score is each game's
    ``oracle_max``, the ceiling beside the static expected maximum."""
    choice: Choice = "random"
    """How each game picks its blocks: the paper's random draw, or the tower belief's chooser
    (:mod:`jenga_core.game.belief_choice`) over the belief fitted with the model
    (``tower_belief.json`` in ``model_dir``, or ``belief_file``)."""
    choice_config: BeliefChoiceConfig = field(default_factory=BeliefChoiceConfig)
    belief_file: Path | None = None
    """The tower belief to choose with (None: the model folder's)."""

    def __post_init__(self) -> None:
        if not 1 <= self.towers <= MAX_TOWERS:
            raise ValueError(f"towers must be 1 to {MAX_TOWERS}, got {self.towers}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be 0 to {MAX_SEED}, got {self.seed}")
        if self.max_pushes is not None and self.max_pushes < 1:
            raise ValueError(f"max_pushes must be at least 1, got {self.max_pushes}")
        if self.inference not in ("window", "hmm"):
            raise ValueError(f"inference must be 'window' or 'hmm', got {self.inference!r}")
        if self.player not in ("hma", "oracle", "exploration"):
            raise ValueError(f"player must be 'hma', 'oracle' or 'exploration', got {self.player!r}")
        if (self.player == "hma") != (self.model_dir is not None):
            raise ValueError("the HMA player needs a model folder (model_dir), the oracle and exploration none")
        if self.player != "hma" and (self.noise or self.sees):
            raise ValueError(f"the {self.player} player plays simulated towers on their true state only")
        if sum((self.noise, self.perception, self.driver is not None)) > 1:
            raise ValueError("noise, perception and a driver exclude each other: the controller sees one of them")
        if self.driver is not None and not self.driver.strip():
            raise ValueError("driver must name a robot driver (jenga.robots entry point), got an empty name")
        if self.segmenter not in ("exact", "classical", "segnet"):
            raise ValueError(f"segmenter must be 'exact', 'classical' or 'segnet', got {self.segmenter!r}")
        if self.sees and self.segmenter == "segnet" and self.segmenter_weights is None:
            raise ValueError("the segnet segmenter needs segmenter_weights (its .npz file)")
        self._check_choice()
        if self.sees:
            self.inference_config()  # validates observation_std

    def _check_choice(self) -> None:
        if self.choice not in CHOICES:
            raise ValueError(f"choice must be one of {', '.join(CHOICES)}, got {self.choice!r}")
        if self.choice == "belief" and self.player != "hma":
            raise ValueError("the belief choice is the HMA player's (the oracle and exploration play in random order)")
        if self.choice == "random" and self.belief_file is not None:
            raise ValueError("a belief file goes with the belief choice")

    @property
    def sees(self) -> bool:
        """Whether the controller sees through a camera (perception, or a driver's)."""
        return self.perception or self.driver is not None

    @property
    def config(self) -> PlayConfig:
        return PlayConfig(max_pushes=self.max_pushes)

    @property
    def observation(self) -> Literal["exact", "noise", "perception", "driver"]:
        """What the controller sees: the true states, them with Gaussian noise, perception, or a
        robot driver's sensors."""
        if self.driver is not None:
            return "driver"
        return "perception" if self.perception else "noise" if self.noise else "exact"

    def inference_config(self) -> InferenceConfig | None:
        """The inference model of the games: with perception, the default one with its observation
        noise set to ``observation_std``; otherwise None (the default)."""
        if not self.sees:
            return None
        base = InferenceConfig()
        return MeasuredInferenceConfig(
            window=base.window,
            concentration=base.concentration,
            noise=base.noise,
            min_std=base.min_std,
            std=tuple(float(x) for x in self.observation_std),
        )

    def params(self) -> dict[str, Any]:
        return {
            "command": "play",
            "model": str(self.model_dir) if self.player == "hma" else self.player,
            "player": self.player,
            "oracle_ceiling": self.oracle_ceiling,
            "model_run": self.model_run,
            "towers": self.towers,
            "tower_seeds": tower_seeds(self.seed, self.towers),
            "observation_noise": self.noise or self.sees,
            "observation": self.observation,
            "perception": self.perception,
            "driver": self.driver,
            "robot_game": asdict(self.robot_game) if self.driver is not None else None,
            "segmenter": self.segmenter if self.sees else None,
            "segmenter_weights": str(self.segmenter_weights) if self.sees and self.segmenter_weights else None,
            "observation_std": list(self.observation_std) if self.sees else None,
            "config": asdict(self.config),
            "controller": asdict(self.controller),
            "inference": self.inference,
            "choice": self.choice,
            "choice_config": asdict(self.choice_config) if self.choice == "belief" else None,
        }

    def belief_path(self) -> Path | None:
        """The tower belief file the games choose with (None: random choice)."""
        if self.choice != "belief":
            return None
        if self.belief_file is not None:
            return self.belief_file
        assert self.model_dir is not None  # the belief choice is the HMA player's
        return self.model_dir / BELIEF_FILE


class Games:
    """Load the model (and, with perception, the segmenter) and open the run with :meth:`open` (a
    bad model or weights file records nothing), then :meth:`run`; returns each game with its
    expected maximum.

    With perception, ``camera`` (if given) is handed a :class:`CameraView` every
    ``camera_every`` samples of each push (its first included), on the worker that steps the
    game: it must return quickly. The monitor's :class:`StepInfo` then carries the perceived
    state (what the robot saw), and each push's perception error is logged as metrics
    (:data:`PERCEPTION_KEYS`).
    """

    kind = RunKind.GAME
    unit = "game"

    def __init__(
        self, store: TrialStore, request: PlayRequest, camera: CameraTap | None = None, camera_every: int = 5
    ) -> None:
        if camera_every < 1:
            raise ValueError(f"camera_every must be at least 1, got {camera_every}")
        self.store = store
        self.request = request
        self.camera = camera
        self.camera_every = camera_every
        self.run_id: int | None = None
        self.model: HMAModel | None = None
        self.belief: LayerPatterns | None = None
        self._movable: dict[int, np.ndarray] = {}
        """Each probed tower's movable blocks as built (the truth the belief is scored on)."""
        self._segmenter: Callable[[], Segmenter | None] | None = None
        self._driver: type[Robot] | None = None

    def open(self, code_version: str = "unknown", session: SessionKind = SessionKind.SIM) -> int:
        if self.request.model_dir is not None:
            try:
                self.model = HMAModel.load(self.request.model_dir)
            except (OSError, ValueError, KeyError) as exc:
                raise StoreError(f"cannot load the model in {self.request.model_dir}: {exc}") from exc
        belief = self.request.belief_path()
        if belief is not None:
            try:
                self.belief = LayerPatterns.load(belief)
            except FileNotFoundError as exc:
                raise StoreError(
                    f"no tower belief at {belief}: fit one from exploration runs with `jenga fit-belief`"
                ) from exc
            except (OSError, ValueError, KeyError) as exc:
                raise StoreError(f"cannot load the tower belief in {belief}: {exc}") from exc
        if self.request.sees:
            try:
                self._segmenter = segmenter_factory(self.request.segmenter, self.request.segmenter_weights)
            except (OSError, ValueError) as exc:
                raise StoreError(f"cannot load the {self.request.segmenter} segmenter: {exc}") from exc
        if self.request.driver is not None:
            try:
                self._driver = load_driver(self.request.driver)
            except RobotError as exc:
                raise StoreError(str(exc)) from exc
        self.run_id = self.store.open_run(
            RunKind.GAME, self.request.params(), seed=self.request.seed, code_version=code_version, session=session
        )
        return self.run_id

    def run(self, monitor: Monitor | None = None) -> list[tuple[GameRecord, int | None]]:
        if self.run_id is None or (self.model is None and self.request.player == "hma"):
            raise RuntimeError("open the games before running them")
        mon = monitor or QuietMonitor()
        run_id, model, req = self.run_id, self.model, self.request
        names = tuple(c.label for c in Concept)
        config = req.config
        mon.opened(run_id, req.towers, self.unit)
        counter = PushCounter()
        samples = SampleCounter()
        inference = req.inference_config()
        seeds = tower_seeds(req.seed, req.towers)
        phases = PushPhases(mon, seeds, config.max_pushes)

        def one(tower_seed: int) -> tuple[GameRecord, int | None]:
            if req.driver is not None:
                return self._driver_game(tower_seed, mon, counter, samples, phases)
            observer, keeping = self._observer(tower_seed)
            try:
                hma: HMAController | None = None
                if model is not None:
                    hma = controller_for(
                        model,
                        tower_seed,
                        req.noise,
                        req.controller,
                        req.inference,
                        inference=inference,
                        observer=observer,
                    )
                controller: GameController = hma or self._player(tower_seed)
                expected = self._expected_max(tower_seed, phases)
                recorder = GamesRecorder(self.store, run_id, names, mon, counter, observer=observer)

                def watch(sim: TowerSim) -> None:
                    if observer is not None:
                        observer.attach(sim)
                    mon.watch(sim)

                def tap(obs: PushObservation, action: np.ndarray) -> None:
                    check_stop(mon)
                    belief = hma.beliefs[-1].probs if hma is not None and hma.beliefs else None
                    state = obs.state
                    if observer is not None and observer.samples:
                        seen = observer.samples[-1]
                        if seen.block == obs.block and seen.step == obs.step:
                            state = seen.estimate  # what the robot saw
                    sample = samples.take()
                    push = counter.value
                    phases.step(tower_seed, obs.step)
                    mon.stepped(StepInfo(push, obs.step, obs.block.index, state, action, belief))
                    if observer is not None and keeping is not None and obs.step % self.camera_every == 0:
                        self._show(obs, observer, keeping, run_id=run_id, push=push, sample=sample)

                game = play_game(
                    tower_seed,
                    controller,
                    config,
                    recorder,
                    expected_max=expected,
                    watch=watch,
                    tap=tap,
                    chooser=None if self.belief is None else self._chooser,
                )
            finally:
                if observer is not None:
                    observer.close()
            game = replace(game, movable=self._movable.get(tower_seed))
            return self._with_oracle(game), expected

        with self.store.closing(run_id):
            check_stop(mon)
            return run_in_order(one, seeds, req.workers, mon)

    def _chooser(self, spec: TowerSpec) -> BlockChooser:
        """The belief's block chooser of a game on ``spec``."""
        if self.belief is None:
            raise RuntimeError("open the games with the belief choice first")
        return BeliefChoice(self.belief, spec, self.request.choice_config)

    def _player(self, tower_seed: int) -> GameController:
        """The model-free player of the request: the oracle, or the exploration policy (its random
        pushes drawn from the tower's ``TowerStream.EXPLORATION_PLAYER`` generator)."""
        if self.request.player == ORACLE:
            return OracleController()
        base = ExplorationConfig()
        rng = tower_rng(tower_seed, TowerStream.EXPLORATION_PLAYER)
        return PolicyController(RandomPushPolicy(rng, heading_sd=base.heading_sd, lateral_sd=base.lateral_sd))

    def _with_oracle(self, game: GameRecord) -> GameRecord:
        """``game`` with the oracle's score on its tower as ``oracle_max`` (``oracle_ceiling``)."""
        if not self.request.oracle_ceiling:
            return game
        ceiling = play_game(game.tower_seed, OracleController(), self.request.config)
        return replace(game, oracle_max=ceiling.score)

    def _expected_max(self, tower_seed: int, phases: PushPhases | None = None) -> int | None:
        """The tower's expected maximum (its movable playable blocks, probed; None when the request
        skips it), keeping which blocks moved as the truth its games' belief is scored on."""
        if not self.request.expected_max:
            return None
        config = self.request.config
        probe = ProbeConfig(tower=config.tower, physics=config.physics, drift_time=0.0)
        on_block = None if phases is None else functools.partial(phases.probing, tower_seed)
        stats = probe_tower(tower_seed, probe, on_block=on_block)
        movable = np.full(3 * config.tower.layers, np.nan)
        for p in stats.blocks:
            movable[3 * p.layer + p.position] = float(p.movable)
        self._movable[tower_seed] = movable
        return round(stats.movable_fraction * len(stats.blocks))

    def _driver_game(
        self, tower_seed: int, mon: Monitor, counter: PushCounter, samples: SampleCounter, phases: PushPhases
    ) -> tuple[GameRecord, int | None]:
        """One game through the request's robot driver, on this worker thread (which owns the
        robot while it plays): connect, reset to the tower, play, disconnect."""
        req, model, run_id = self.request, self.model, self.run_id
        if self._driver is None or self._segmenter is None or model is None or run_id is None:
            raise RuntimeError("open the games before running them")
        segmenter = self._segmenter()
        keeping = KeepingPatch(segmenter) if segmenter is not None and self.camera is not None else None
        controller = controller_for(
            model, tower_seed, False, req.controller, req.inference, inference=req.inference_config()
        )
        recorder = GamesRecorder(self.store, run_id, tuple(c.label for c in Concept), mon, counter)
        robot = self._driver()
        robot.connect()
        try:
            expected: int | None = None
            if robot.capabilities.resettable:
                robot.reset(tower_seed)
                # the tower is the emulator's, built from the seed: a simulated probe of the same
                # seed knows its movable blocks; a real tower's ceiling is unknown (None)
                expected = self._expected_max(tower_seed, phases)
            sim = getattr(robot, "sim", None)  # an emulator's simulation, for the live 3D view
            if isinstance(sim, TowerSim):
                mon.watch(sim)
            looked: list[BlockEstimator] = []

            def seen(_: RobotObservation, estimator: BlockEstimator) -> None:
                looked[:] = [estimator]  # the frame the next step's state was estimated from

            def tap(obs: PushObservation, action: np.ndarray) -> None:
                check_stop(mon)
                belief = controller.beliefs[-1].probs if controller.beliefs else None
                sample, push = samples.take(), counter.value
                phases.step(tower_seed, obs.step)
                mon.stepped(StepInfo(push, obs.step, obs.block.index, obs.state, action, belief))
                if keeping is not None and looked and obs.step % self.camera_every == 0:
                    self._show_estimate(looked[0], keeping, run_id=run_id, push=push, step=obs.step, sample=sample)

            options = replace(req.robot_game, reset=False, seed=tower_seed)
            game = play_robot_game(
                robot,
                controller,
                req.config,
                recorder,
                expected,
                tower_seed=tower_seed,
                segmenter=keeping or segmenter,
                options=options,
                tap=tap,
                seen=seen,
                chooser=None if self.belief is None else self._chooser,
            )
        finally:
            robot.disconnect()
        for push, estimates, truth in zip(recorder.ordinals, game.estimates, game.truths, strict=True):
            if truth is not None and len(estimates):
                errors = estimates - truth.states
                rms = np.sqrt(np.mean(errors * errors, axis=0))
                for key, value in zip(PERCEPTION_KEYS, rms, strict=True):
                    self.store.log_metric(run_id, key, float(value), push, StepKind.PUSH)
        # a resettable driver's tower is a simulated one of the same seed: the oracle can play it
        if expected is None:
            return game, None
        return self._with_oracle(replace(game, movable=self._movable.get(tower_seed))), expected

    def _show_estimate(
        self, estimator: BlockEstimator, keeping: KeepingPatch, *, run_id: int, push: int, step: int, sample: int
    ) -> None:
        tracker, patch, labels, block = estimator.tracker, keeping.patch, estimator.last_labels, estimator.block
        if self.camera is None or tracker is None or patch is None or labels is None or block is None:
            return
        self.camera(
            CameraView(
                run_id=run_id,
                push=push,
                step=step,
                sample=sample,
                block=block.index,
                patch=np.array(patch, dtype=np.uint8),
                labels=np.array(labels, dtype=np.int32),
                tracked=np.asarray(tracker.overlay(tracker.states()[-1]), dtype=bool),
            )
        )

    def _observer(self, tower_seed: int) -> tuple[PerceivedState | None, KeepingPatch | None]:
        """A game's perceived-state observer (None without perception), its sensor noise seeded by
        the tower's seed, and the segmenter wrapper that keeps the camera patch (None when no
        camera view is asked for, or with exact masks: no image is segmented)."""
        if not self.request.perception:
            return None, None
        if self._segmenter is None:
            raise RuntimeError("open the games before running them")
        segmenter = self._segmenter()
        keeping = KeepingPatch(segmenter) if segmenter is not None and self.camera is not None else None
        observer = PerceivedState(keeping or segmenter, PerceivedConfig(seed=tower_seed))
        return observer, keeping

    def _show(
        self,
        obs: PushObservation,
        observer: PerceivedState,
        keeping: KeepingPatch,
        *,
        run_id: int,
        push: int,
        sample: int,
    ) -> None:
        tracker, patch, labels = observer.tracker, keeping.patch, observer.last_labels
        if self.camera is None or tracker is None or patch is None or labels is None:
            return
        tracked = np.asarray(tracker.overlay(tracker.states()[-1]), dtype=bool)
        self.camera(
            CameraView(
                run_id=run_id,
                push=push,
                step=obs.step,
                sample=sample,
                block=obs.block.index,
                patch=np.array(patch, dtype=np.uint8),
                labels=np.array(labels, dtype=np.int32),
                tracked=tracked,
            )
        )
