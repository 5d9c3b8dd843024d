"""A whole Jenga game through any robot driver: the rig of a robot session.

:func:`play_robot_game` is :func:`jenga_core.game.play.play_game` for a
:class:`~jenga_core.robot.interface.Robot` instead of a :class:`~jenga_core.sim.tower.TowerSim`:
the same game loop (:class:`~jenga_core.game.play.GameLoop`: choose an untried block at random
from the tower seed, push it under the controller's policy, let the tower settle and check it,
extract and place it once it is out past the trigger, settle and check again) on a
:class:`RobotRig`, the same records (:class:`~jenga_core.game.play.GameRecord`, so the store, the
recorder and Table 1 take them unchanged), but everything the game knows comes through the driver:

- **Aiming**: from the driver's :class:`~jenga_core.robot.interface.RigCalibration` (the tower's
  design, the camera, the fingertip): each push's frame is the block's nominal slot (origin under
  the slot's centre on the table, x along the block), its pre-contact pose ``standoff`` short of
  the block's end face, at the slot's height.
- **Moving**: a free-space transfer (:mod:`jenga_core.robot.transfer`) to the pre-contact pose,
  guarded (contact on the way in means ``NO_ACCESS``); then each sample is one
  :class:`~jenga_core.robot.interface.Motion`, the next 1 mm fingertip target along the policy's
  heading (``PushConfig.step_length``, as the push primitive computes it), held for the step's
  length over ``PushConfig.speed`` (plus ``settle_time``); after the push the fingertip backs out
  along the push axis to the keep-out circle at once, as a robot retracts.
- **Seeing and feeling**: after every motion ``robot.observe()``; the state ``s_t`` the controller
  sees is estimated from that observation alone: ``q`` from the camera image
  (:class:`~jenga_core.robot.estimator.BlockEstimator`: segment, template match, Viterbi), ``f``
  the robot's filtered force rotated into the push frame, ``J`` its reported fingertip in the push
  frame, ``p`` (the tower's perturbation) from the camera image too
  (:class:`~jenga_core.perception.perturbation.PerturbationEstimator`: every other block aligned
  against the game's first frame, the pushed block, the fingertip and the blocks moved, taken out or
  laid on top accounted for). ``RobotGameConfig.perturbation_source = "truth"`` takes it from the
  ground truth plus Gaussian noise instead (the sensing layer's model, as
  :class:`~jenga_core.robot.perceived.PerceivedState` has it), for drivers with ground truth.
- **Deciding on the estimates**: the force limit, the extraction trigger and the push's length
  (commanded travel) are decided on the readings and estimates, as a real robot must. The force
  limit is a guarded move: after every motion of a sample the force is read (``observe(image=False)``)
  and the sample stops at the first reading above ``PushConfig.force_limit`` (as the push primitive
  checks every physics step), on the in-plane force with the sensor filter's lag undone
  (:class:`LagCompensated`: the first-order filter's equation solved for its input, the filter's
  cut-off from the driver, :class:`~jenga_core.robot.interface.FilteredForceSensor`, or
  ``RobotGameConfig.force_filter_cutoff``). The
  filtered reading itself lags a stuck block's climbing force by the filter's time constant (32 ms
  at 5 Hz, two and a half 12.5 ms samples): tripped on it, the limit let the true force reach 2 to
  3 N (the stuck blocks' break-free range) before the fingertip stopped. The state's ``f`` stays
  the filtered reading (the paper's "low-pass filtered measurement"). The trigger needs the estimated
  ``q_x`` at it *and* the fingertip's commanded travel past the standoff at it too (a block is not
  out further than the fingertip pushed it), the travel by ``RobotGameConfig.handover_margin``
  beyond it (an off-centre push turns the block, whose centre then travels less than the
  fingertip): a camera estimate running a few millimetres ahead (the learned segmenter's, on a
  high block) no longer hands over to a gripper that cannot grasp.
- **Extract/place**: through the driver's :class:`~jenga_core.robot.interface.Manipulator`, into a
  top slot drawn as ``play_game`` draws it. A driver without one ends the game at the first
  extractable block (:attr:`RobotGameEnd.NO_MANIPULATOR`).
- **Watching the tower**: from ground truth when the driver has it (``capabilities.ground_truth``:
  the paper's criteria, :class:`~jenga_core.robot.tower_watch.TruthWatch`), else from the camera
  (the tower's silhouette, :class:`~jenga_core.robot.tower_watch.SilhouetteWatch`).
- **Stopping**: an :class:`~jenga_core.robot.interface.EmergencyStop` (``robot.stop()`` from any
  thread) ends the game at the next motion or reading: the record holds the pushes and extractions
  completed before it (:attr:`RobotGameEnd.EMERGENCY_STOP`); the push it cut short is kept apart
  (:attr:`RobotGameRecord.interrupted`), never in the pushes. Any other exception (a cancel raised
  by the caller's ``tap`` or listener, a failure of the code around the robot) first backs the
  fingertip out of the tower from where the robot reports it and parks it, then goes on; an
  emergency stop is the one exit that does not move the robot.

Records carry what the robot knew: a :class:`~jenga_core.primitives.records.Sample`'s ``state`` and
``next_state`` are the estimates, its ``block_pose`` the perceived pose (world frame), its
``finger_position`` the reported fingertip and its ``wrist_force`` the filtered force. Where the
driver has ground truth, the true states and poses are kept apart, for scoring only:
:attr:`RobotGameRecord.truths` (one :class:`PushTruth` a push), and
:meth:`RobotGameRecord.truth_record` gives the game with the samples' world-frame fields set to
the truth (the store's ground-truth columns).

Threads: call it from the thread that owns the robot (the emulated rig: the one that connected it);
``robot.stop()`` may come from any thread.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import numpy as np

from jenga_core.game.choice import BlockChooser
from jenga_core.game.play import (
    GameController,
    GameListener,
    GameLoop,
    GameRecord,
    NoGameListener,
    PlayConfig,
)
from jenga_core.game.termination import Termination
from jenga_core.perception.segment import Segmenter
from jenga_core.primitives.push import PushPolicy, PushTap
from jenga_core.primitives.records import STATE_DIM, ExtractionRecord, PushRecord
from jenga_core.robot.force_filter import LagCompensated
from jenga_core.robot.game_config import MAX_HANDOVER_MARGIN, RobotGameConfig
from jenga_core.robot.interface import EmergencyStop, Manipulator, Robot, RobotError
from jenga_core.robot.player import RobotPlayer
from jenga_core.robot.robot_push import FrameHook, PushTruth, RobotPush
from jenga_core.robot.transfer import TransferResult
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.settle import SettleConfig

__all__ = [
    "MAX_HANDOVER_MARGIN",
    "FrameHook",
    "LagCompensated",
    "NoManipulatorError",
    "PushTruth",
    "RobotGameConfig",
    "RobotGameEnd",
    "RobotGameRecord",
    "RobotPlayer",
    "RobotPush",
    "RobotRig",
    "play_robot_game",
    "termination_for",
]
"""The game's names, and those of its parts (the config, the player, the push, the force filter)
that callers have always imported from here."""


class RobotGameEnd(enum.StrEnum):
    """Why a robot game ended."""

    TERMINATED = "terminated"
    """A termination criterion held (``GameRecord.termination`` says which)."""
    EMERGENCY_STOP = "emergency_stop"
    """The robot was emergency-stopped."""
    NO_MANIPULATOR = "no_manipulator"
    """A block was out far enough to extract, and the driver has no gripper (no Manipulator)."""
    ROBOT_ERROR = "robot_error"
    """The driver refused something (a :class:`RobotError` other than a stop); ``reason`` says what."""


def termination_for(end: RobotGameEnd) -> Termination:
    """The ``GameRecord.termination`` of a game that ended otherwise than by a termination
    criterion (``end`` not ``TERMINATED``): the game layer's member of the same name."""
    if end == RobotGameEnd.TERMINATED:
        raise ValueError("a game ended by a termination criterion has that criterion as its termination")
    return Termination(end.value)


@dataclass(frozen=True, eq=False)
class RobotGameRecord(GameRecord):
    """A :class:`GameRecord` played through a driver, with how it ended and the truth kept apart.

    ``end`` and ``reason``: why it ended (``termination`` holds the criterion when ``end`` is
    ``TERMINATED``, else :func:`termination_for`; ``reason`` is empty for a plain termination, or
    says why the fingertip was not parked after it); ``truths``: one :class:`PushTruth` a push (None
    without ground truth or samples); ``estimates``: the estimated ``s_0 .. s_T`` of each push
    (T + 1, 9); ``interrupted``: the push an emergency stop cut short (its samples so far), not in
    ``pushes``; ``transfers``: every transfer move of the game, in order; ``ground_truth``: whether
    the driver gave it. ``sim_time`` is the robot's clock over the game.
    """

    end: RobotGameEnd = RobotGameEnd.TERMINATED
    reason: str = ""
    truths: tuple[PushTruth | None, ...] = ()
    estimates: tuple[np.ndarray, ...] = ()
    interrupted: PushRecord | None = None
    transfers: tuple[TransferResult, ...] = ()
    ground_truth: bool = False

    def errors(self) -> np.ndarray:
        """``estimate - truth`` of every state of every push with truth, (n, 9), SI units."""
        rows = [est - truth.states for est, truth in zip(self.estimates, self.truths, strict=True) if truth is not None]
        return np.vstack(rows) if rows else np.zeros((0, STATE_DIM))

    def truth_record(self) -> GameRecord:
        """The game with each sample's ``block_pose``, ``finger_position`` and ``wrist_force`` set to
        the ground truth after the step (the store's ground-truth columns); the states stay the
        estimates. Raises ValueError without ground truth."""
        if not self.ground_truth:
            raise ValueError("this robot game has no ground truth: its driver gave none")
        pushes = []
        for record, truth in zip(self.pushes, self.truths, strict=True):
            if truth is None:
                pushes.append(record)
                continue
            samples = tuple(
                replace(
                    s,
                    block_pose=truth.block_poses[k + 1].copy(),
                    finger_position=truth.finger_positions[k + 1].copy(),
                    wrist_force=truth.forces[k + 1].copy(),
                )
                for k, s in enumerate(record.samples)
            )
            pushes.append(replace(record, samples=samples))
        return GameRecord(
            tower_seed=self.tower_seed,
            spec=self.spec,
            pushes=tuple(pushes),
            extractions=self.extractions,
            score=self.score,
            expected_max=self.expected_max,
            termination=self.termination,
            belief_traces=self.belief_traces,
            sim_time=self.sim_time,
            wall_time=self.wall_time,
        )


def play_robot_game(
    robot: Robot,
    controller: GameController,
    config: PlayConfig | None = None,
    listener: GameListener | None = None,
    expected_max: int | None = None,
    *,
    tower_seed: int,
    segmenter: Segmenter | None = None,
    options: RobotGameConfig | None = None,
    tap: PushTap | None = None,
    seen: FrameHook | None = None,
    chooser: Callable[[TowerSpec], BlockChooser] | None = None,
) -> RobotGameRecord:
    """Play one game with ``controller`` on the tower in front of ``robot`` (connected, owned by
    this thread; see the module docstring).

    ``tower_seed`` seeds the block choice and the top slots (as in ``play_game``) and names the
    tower: a resettable driver is first reset to that tower (``options.reset``); a real rig plays
    the tower its operator built. ``config``: the push primitive (``config.push``), the extraction
    trigger (``config.extract.trigger_displacement``), the termination criteria and the push budget
    (``max_pushes``); its tower, physics and settle settings are the driver's business and unused
    here. ``segmenter``: the camera's segmenter, None for exact masks from the driver's ground
    truth. ``tap`` is told each push step, ``seen`` each camera observation of a push. The
    ``listener`` hears the game as from ``play_game``; ``chooser`` makes its block chooser for the
    tower (None: the paper's random choice). A :class:`RobotError` before the game
    starts (not connected, no calibration) propagates; during it, it ends the game (``end``).
    """
    config = config or PlayConfig()
    options = options or RobotGameConfig()
    wall0 = time.perf_counter()
    if options.reset and robot.capabilities.resettable:
        robot.reset(tower_seed)
    player = RobotPlayer(robot, config, options, segmenter)
    events = listener or NoGameListener()
    game = _RobotGame(player, controller, config, events, tower_seed, tap=tap, seen=seen, chooser=chooser)
    game.play()
    record = game.record(expected_max, time.perf_counter() - wall0)
    game.events.game_ended(record)
    return record


class NoManipulatorError(RobotError):
    """A block is out far enough to extract, and the driver has no gripper (no Manipulator)."""


class RobotRig:
    """The :class:`~jenga_core.game.rig.GameRig` of a robot session: the primitives through a
    :class:`RobotPlayer` (pushes perceived as they go, transfers, the tower watched from ground
    truth or the camera) and the driver's :class:`~jenga_core.robot.interface.Manipulator`; settling
    is the player's hold-and-watch (:meth:`RobotPlayer.settle`, with ``play.settle``). It keeps every
    :class:`RobotPush` it made in :attr:`pushed`."""

    def __init__(self, player: RobotPlayer, settle: SettleConfig | None, seen: FrameHook | None = None) -> None:
        self.player = player
        self.settle_config = settle
        self.seen = seen
        robot = player.robot
        self.manipulator = robot if isinstance(robot, Manipulator) else None
        self.pushed: list[RobotPush] = []

    @property
    def spec(self) -> TowerSpec:
        return self.player.spec

    @property
    def time(self) -> float:
        return self.player.time

    def push(
        self, block: BlockId, policy: PushPolicy, *, extract_displacement: float, tap: PushTap | None
    ) -> PushRecord:
        done = self.player.push(block, policy, extract_displacement=extract_displacement, tap=tap, seen=self.seen)
        self.pushed.append(done)
        return done.record

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        if self.manipulator is None:
            raise NoManipulatorError(
                f"block {block} is out far enough to extract, and {type(self.player.robot).__name__} has no "
                "gripper (it does not implement Manipulator.extract_place)"
            )
        extraction = self.manipulator.extract_place(block, slot)
        self.player.extracted(block, extraction)
        return extraction

    def settle(self) -> None:
        if self.settle_config is not None:
            self.player.settle(self.settle_config)

    def check(self) -> Termination | None:
        return self.player.check()


class _RobotGame:
    """The state of one game in :func:`play_robot_game`: the game loop on a :class:`RobotRig`, and
    how the game ended beyond the termination criteria."""

    def __init__(
        self,
        player: RobotPlayer,
        controller: GameController,
        config: PlayConfig,
        events: GameListener,
        seed: int,
        *,
        tap: PushTap | None,
        seen: FrameHook | None,
        chooser: Callable[[TowerSpec], BlockChooser] | None = None,
    ) -> None:
        self.player, self.seed = player, seed
        self.rig = RobotRig(player, config.settle, seen)
        choice = chooser(self.rig.spec) if chooser is not None else None
        self.loop = GameLoop(self.rig, controller, seed, config, events, tap=tap, chooser=choice)
        self.events = events
        self.end, self.reason = RobotGameEnd.TERMINATED, ""
        self.interrupted: PushRecord | None = None

    def play(self) -> None:
        """Play until a termination holds or the game ends otherwise (``end``)."""
        try:
            self.loop.play()
        except EmergencyStop as stop:
            self.end, self.reason, self.interrupted = RobotGameEnd.EMERGENCY_STOP, str(stop), self.player.interrupted
            self.loop.keep_pushed()
            return
        except NoManipulatorError as err:
            self.end, self.reason = RobotGameEnd.NO_MANIPULATOR, str(err)
            self.loop.keep_pushed()
            return
        except RobotError as err:
            self.end, self.reason = RobotGameEnd.ROBOT_ERROR, f"{type(err).__name__}: {err}"
            self.loop.keep_pushed()
            return
        except BaseException as exc:
            # not the robot's doing: a cancel raised by the caller's tap or listener, or a failure
            # of the code around the robot, perhaps with the fingertip inside the tower
            self._leave_safely(exc)
            raise
        if self.player.options.park:
            try:
                self.player.park()
            except RobotError as err:  # the game itself is over and recorded: say why it is not parked
                self.reason = f"not parked: {type(err).__name__}: {err}"

    def _leave_safely(self, exc: BaseException) -> None:
        """Before ``exc`` goes on: back the fingertip out of the tower from where the robot says it
        is, and park it (``options.park``); what stopped that is added to ``exc`` as a note."""
        player = self.player
        try:
            player.here = np.asarray(player.robot.observe(image=False).finger_position, dtype=float).copy()
            if player.options.park:
                player.park()
            else:
                player.retreat()
        except RobotError as err:
            exc.add_note(f"the fingertip was not backed out of the tower: {type(err).__name__}: {err}")

    def record(self, expected_max: int | None, wall_time: float) -> RobotGameRecord:
        loop, player = self.loop, self.player
        termination = loop.termination if self.end == RobotGameEnd.TERMINATED else termination_for(self.end)
        if termination is None:  # the loop ends with a termination or another end
            raise AssertionError("a robot game ended without a reason")
        base = loop.record(expected_max, player.time - player.time0, wall_time)
        pushed = self.rig.pushed[: len(loop.pushes)]
        played = {f.name: getattr(base, f.name) for f in fields(GameRecord)}
        played["termination"] = termination
        return RobotGameRecord(
            **played,
            end=self.end,
            reason=self.reason,
            truths=tuple(p.truth for p in pushed),
            estimates=tuple(p.estimates for p in pushed),
            interrupted=self.interrupted,
            transfers=tuple(player.transfers),
            ground_truth=player.source is not None,
        )
