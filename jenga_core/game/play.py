"""The game-play state machine (Materials and Methods: the game play unit is a hand-coded
state machine that sequences the primitives and monitors the tower).

States: CHOOSE an untried playable block at random (seeded) -> PUSH it under the controller's
push policy -> SETTLE: let the tower come to rest (every block slower than a set speed, bounded
in time) -> CHECK the termination criteria on the settled tower -> if the block is out past the
extraction trigger, EXTRACT/PLACE it into a random free top slot (the placement judged once the
tower has settled) -> CHECK -> back to CHOOSE, until a termination holds: all playable blocks
tried, a block dropped, the tower toppled, or the push budget spent.

The score is the number of consecutive successful extractions (blocks placed on top) from the
start until the first failed extraction or the end of the game. A block the gripper refuses
(it is not out far enough) was never extracted: its push failed (``PushEnd.UNGRASPABLE``), and
the streak goes on.

One loop, :class:`GameLoop`, plays every game: on a simulated tower (:class:`SimRig`, through
:func:`play_game`) and on a robot's (:class:`~jenga_core.robot.game.RobotRig`, through
:func:`~jenga_core.robot.game.play_robot_game`), behind the :class:`~jenga_core.game.rig.GameRig`
protocol. The game layer knows no controller: a :class:`GameController` hands it a
:class:`~jenga_core.primitives.push.PushPolicy` for each block (the HMA controller implements
the protocol; :class:`PolicyController` wraps any fixed push policy). A controller that is also
:class:`Foresight` (the oracle, :mod:`jenga_core.game.oracle`) is let try each turn on a
:class:`~jenga_core.game.rig.Rewindable` rig first: a turn it does not accept is undone and its
block skipped.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from jenga_core.game.choice import BlockChooser, RandomChoice
from jenga_core.game.rig import GameRig, Rewindable
from jenga_core.game.sim_rig import SimRig
from jenga_core.game.termination import Termination, TerminationConfig
from jenga_core.primitives.extract import ExtractConfig, TopLayout
from jenga_core.primitives.push import PushConfig, PushPolicy, PushTap
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.sim.blocks import BlockId, Position, TowerConfig, TowerSpec
from jenga_core.sim.physics import PhysicsConfig
from jenga_core.sim.settle import SettleConfig
from jenga_core.sim.streams import TowerStream, tower_rng
from jenga_core.sim.tower import TowerSim


class GameController(Protocol):
    """What plays the pushes of a game: a push policy per block, and what it saw of the push."""

    def begin_push(self, block: BlockId) -> PushPolicy:
        """The policy that pushes ``block`` now (its ``start`` is called by the push)."""
        ...

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        """Told the push's record; returns its belief trace (steps, 4) over the concepts, or None."""
        ...


@dataclass
class PolicyController:
    """A :class:`GameController` that pushes every block with one fixed ``policy`` (baselines,
    the non-HMA MPC, a constant push). It has no beliefs."""

    policy: PushPolicy

    def begin_push(self, block: BlockId) -> PushPolicy:
        return self.policy

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        return None


GAME_PUSH = PushConfig(max_perturbation_rise=0.0006)
"""The push primitive of a game: the exploration policy's push, stopped once the tower's
perturbation has risen 0.6 mm (``PushConfig.max_perturbation_rise``; chosen on validation towers,
``jenga_core/DECISIONS.md``)."""


@dataclass(frozen=True)
class PlayConfig:
    """Everything that decides a game, besides its tower seed and controller."""

    tower: TowerConfig = field(default_factory=TowerConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    push: PushConfig = GAME_PUSH
    extract: ExtractConfig = field(default_factory=lambda: ExtractConfig(settle=SettleConfig()))
    """Extract/place; by default the placement is judged once the tower has settled."""
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    settle: SettleConfig | None = field(default_factory=SettleConfig)
    """How the tower settles after every primitive, before the termination check (None: the next
    action follows at once)."""
    settle_time: float = 1.0
    """Simulated seconds the new tower settles before play, s."""
    max_pushes: int | None = None
    """Stop after this many pushes (quick games, tests; None: no budget)."""


@dataclass(frozen=True)
class GameRecord:
    """One game on one tower.

    ``score``: consecutive placed extractions from the start; ``expected_max``: the tower's
    expected maximum (its movable playable blocks) when the caller knows it; ``belief_traces``:
    one entry per push, the controller's belief trace (steps, 4) or None. ``sim_time`` is
    simulated seconds, ``wall_time`` seconds it took. ``skipped``: blocks a foresighted
    controller (the oracle) chose not to play, in the order they were drawn; ``oracle_max``: the
    oracle's score on the same tower (:mod:`jenga_core.game.oracle`, the reference ceiling) when
    the caller measured it.
    """

    tower_seed: int
    spec: TowerSpec
    pushes: tuple[PushRecord, ...]
    extractions: tuple[ExtractionRecord, ...]
    score: int
    expected_max: int | None
    termination: Termination
    belief_traces: tuple[np.ndarray | None, ...]
    sim_time: float
    wall_time: float
    skipped: tuple[BlockId, ...] = ()
    oracle_max: int | None = None
    tower_beliefs: tuple[np.ndarray, ...] = ()
    """The chooser's belief over the tower (:meth:`~jenga_core.game.choice.BlockChooser.loose`),
    when it keeps one: entry ``k`` after ``k`` pushes (entry 0 before the first)."""
    movable: np.ndarray | None = None
    """The truth, for evaluation only, when the caller probed the tower: 1.0 where a block of
    the tower as built moved 15 mm under the force limit (:mod:`jenga_core.game.movability`),
    0.0 where not, NaN above the playable layers; by block index (3 * layers,)."""

    @property
    def n_samples(self) -> int:
        return sum(len(p.samples) for p in self.pushes)

    @property
    def placed(self) -> int:
        """Extractions that ended with the block placed (consecutive or not)."""
        return sum(e.end == ExtractionEnd.PLACED for e in self.extractions)


class GameListener(Protocol):
    """Told what happens during a game (a recorder, a progress bar, a viewer)."""

    def game_started(self, spec: TowerSpec) -> None: ...

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None: ...

    def extracted(self, record: ExtractionRecord) -> None: ...

    def game_ended(self, record: GameRecord) -> None: ...

    def believed(self, loose: np.ndarray) -> None:
        """The chooser's belief over the tower: P(loose) by block index (3 * layers,), NaN where
        none; heard before the first push and after every turn."""
        ...


class NoGameListener:
    """A :class:`GameListener` that does nothing; subclass it to hear some events."""

    def game_started(self, spec: TowerSpec) -> None:
        return None

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
        return None

    def extracted(self, record: ExtractionRecord) -> None:
        return None

    def game_ended(self, record: GameRecord) -> None:
        return None

    def believed(self, loose: np.ndarray) -> None:
        return None


def consecutive_score(extractions: Sequence[ExtractionRecord]) -> int:
    """Placed extractions from the first one until the first that was not placed (a refused
    grasp, ``NOT_EXTRACTABLE``, is no extraction and does not end the streak)."""
    n = 0
    for e in extractions:
        if e.end == ExtractionEnd.NOT_EXTRACTABLE:
            continue
        if e.end != ExtractionEnd.PLACED:
            break
        n += 1
    return n


@dataclass(frozen=True, eq=False)
class Turn:
    """One turn of a game: the block drawn, its push (the end ``UNGRASPABLE`` when the gripper
    refused it), the controller's belief trace, the extraction (None when the push did not hand
    over, or the gripper refused), and the termination that held after it."""

    block: BlockId
    push: PushRecord
    trace: np.ndarray | None
    extraction: ExtractionRecord | None
    termination: Termination | None


@runtime_checkable
class Foresight(Protocol):
    """A controller that may see a turn played before it is taken (on a rewindable rig): the
    loop plays the turn, asks :meth:`accept`, and undoes it (skipping the block) if not."""

    def accept(self, turn: Turn) -> bool:
        """Whether to keep ``turn`` (else the rig is rewound and its block skipped)."""
        ...


class GameLoop:
    """The game unit: one game of ``controller`` on ``rig`` (see the module docstring).

    ``chooser`` picks each block (None: the paper's :class:`~jenga_core.game.choice.RandomChoice`).
    Block choice and top slots draw from the tower's ``TowerStream.GAME`` generator, so the
    same seed, rig and (deterministic) controller give the same game. ``listener`` hears the game,
    ``tap`` each push step. :meth:`play` runs it to the end; what it has done so far is kept in
    :attr:`pushes`, :attr:`traces`, :attr:`extractions` and :attr:`skipped` (a robot game that an
    emergency stop cuts short keeps them).
    """

    def __init__(
        self,
        rig: GameRig,
        controller: GameController,
        tower_seed: int,
        config: PlayConfig,
        listener: GameListener | None = None,
        *,
        tap: PushTap | None = None,
        chooser: BlockChooser | None = None,
    ) -> None:
        self.rig, self.controller, self.tower_seed, self.config = rig, controller, tower_seed, config
        self.chooser: BlockChooser = chooser or RandomChoice()
        self.tower_beliefs: list[np.ndarray] = []
        self.events: GameListener = listener or NoGameListener()
        self.tap = tap
        self.rng = tower_rng(tower_seed, TowerStream.GAME)
        self.layout = TopLayout(first_layer=rig.spec.layers)
        self.untried = rig.spec.playable_blocks()
        self.pushes: list[PushRecord] = []
        self.traces: list[np.ndarray | None] = []
        self.extractions: list[ExtractionRecord] = []
        self.skipped: list[BlockId] = []
        self.termination: Termination | None = None
        self._pending: tuple[PushRecord, np.ndarray | None] | None = None
        self._foresight = controller if isinstance(controller, Foresight) and isinstance(rig, Rewindable) else None

    def play(self) -> Termination:
        """Play turns until a termination holds; returns it."""
        self.events.game_started(self.rig.spec)
        self._believe()
        while self.termination is None:
            self.termination = self.turn()
        return self.termination

    def turn(self) -> Termination | None:
        """Draw the next block and play it (or end the game): the termination that holds after it."""
        if not self.untried:
            return Termination.ALL_EXPLORED
        if self.config.max_pushes is not None and len(self.pushes) >= self.config.max_pushes:
            return Termination.PUSH_BUDGET
        index = self.chooser.choose(self.untried, self.rng)
        if index is None:  # the chooser passes: nothing left is worth a push
            self.skipped.extend(self.untried)
            self.untried = []
            return Termination.ALL_EXPLORED
        block = self.untried.pop(index)
        if self._foresight is not None:
            return self._foreseen(block, self._foresight)
        return self._take(self._act(block))

    def _foreseen(self, block: BlockId, foresight: Foresight) -> Termination | None:
        rig = self.rig
        assert isinstance(rig, Rewindable)
        mark = rig.mark()
        rng_state = self.rng.bit_generator.state
        occupied = dict(self.layout.occupied)
        turn = self._act(block, quiet=True)
        if foresight.accept(turn):
            return self._take(turn)
        rig.rewind(mark)
        self.rng.bit_generator.state = rng_state
        self.layout.occupied = occupied
        self.skipped.append(block)
        return None

    def _act(self, block: BlockId, *, quiet: bool = False) -> Turn:
        """Push ``block``, settle, check; hand over to extract/place, settle, check. Tells the
        listener nothing (:meth:`_take` does)."""
        rig, config = self.rig, self.config
        trigger = config.extract.trigger_displacement
        record = rig.push(
            block, self.controller.begin_push(block), extract_displacement=trigger, tap=None if quiet else self.tap
        )
        trace = self.controller.end_push(record)
        self._pending = None if quiet else (record, trace)
        rig.settle()
        termination = rig.check()
        extraction: ExtractionRecord | None = None
        if termination is None and record.end == PushEnd.EXTRACTABLE:
            free = self.layout.free_slots()
            slot = free[int(self.rng.integers(len(free)))]
            extraction = rig.extract_place(block, slot)
            if extraction.end == ExtractionEnd.NOT_EXTRACTABLE:
                record, extraction = replace(record, end=PushEnd.UNGRASPABLE), None
            else:
                if extraction.end in (ExtractionEnd.PLACED, ExtractionEnd.TOWER_DISTURBED):
                    self.layout.occupied[slot] = block.index
                rig.settle()
                termination = rig.check()
        return Turn(block, record, trace, extraction, termination)

    def keep_pushed(self) -> None:
        """Keep the push of a turn that was cut short after it (the robot refused a later motion,
        or was stopped): the listener hears it, with no extraction."""
        if self._pending is not None:
            record, trace = self._pending
            self._pending = None
            self.pushes.append(record)
            self.traces.append(trace)
            self.events.pushed(record, trace)

    def _take(self, turn: Turn) -> Termination | None:
        self._pending = None
        self.pushes.append(turn.push)
        self.traces.append(turn.trace)
        self.events.pushed(turn.push, turn.trace)
        if turn.extraction is not None:
            self.extractions.append(turn.extraction)
            self.events.extracted(turn.extraction)
        self.chooser.observe(turn.block, turn.push, turn.extraction)
        self._believe()
        return turn.termination

    def _believe(self) -> None:
        loose = self.chooser.loose()
        if loose is not None:
            self.tower_beliefs.append(loose)
            self.events.believed(loose)

    def record(self, expected_max: int | None, sim_time: float, wall_time: float) -> GameRecord:
        """The game so far as a :class:`GameRecord` (its termination: the one that held, or
        ``ALL_EXPLORED`` before any)."""
        return GameRecord(
            tower_seed=self.tower_seed,
            spec=self.rig.spec,
            pushes=tuple(self.pushes),
            extractions=tuple(self.extractions),
            score=consecutive_score(self.extractions),
            expected_max=expected_max,
            termination=self.termination or Termination.ALL_EXPLORED,
            belief_traces=tuple(self.traces),
            sim_time=sim_time,
            wall_time=wall_time,
            skipped=tuple(self.skipped),
            tower_beliefs=tuple(self.tower_beliefs),
        )


def sim_rig(sim: TowerSim, config: PlayConfig) -> SimRig:
    """The simulated rig of a game on ``sim`` under ``config``."""
    return SimRig(sim, config.push, config.extract, config.termination, config.settle)


def play_game(
    tower_seed: int,
    controller: GameController,
    config: PlayConfig | None = None,
    listener: GameListener | None = None,
    expected_max: int | None = None,
    *,
    watch: Callable[[TowerSim], None] | None = None,
    tap: PushTap | None = None,
    chooser: Callable[[TowerSpec], BlockChooser] | None = None,
) -> GameRecord:
    """Play one game on a new simulated tower built from ``tower_seed`` with ``controller``
    (a :class:`GameLoop` on a :class:`SimRig`).

    Block choice and extraction slots draw from a generator seeded by ``tower_seed``; the same
    seed, config and (deterministic) controller give the same game. ``watch`` is handed the
    tower's sim once built, ``tap`` each push step (as in :func:`explore_tower`); ``chooser``
    makes the game's block chooser for its tower (None: the paper's random choice).
    """
    config = config or PlayConfig()
    wall0 = time.perf_counter()
    spec = TowerSpec.sample(tower_seed, config.tower)
    sim = TowerSim(spec, config.physics, settle_time=config.settle_time)
    if watch is not None:
        watch(sim)
    choice = chooser(spec) if chooser is not None else None
    loop = GameLoop(sim_rig(sim, config), controller, tower_seed, config, listener, tap=tap, chooser=choice)
    loop.play()
    game = loop.record(expected_max, sim.time, time.perf_counter() - wall0)
    loop.events.game_ended(game)
    return game


# -- Table 1 -----------------------------------------------------------------------------


class PlayedTower(Protocol):
    """A run on one tower: a game's :class:`GameRecord` or an exploration's ``TowerRun``."""

    @property
    def pushes(self) -> tuple[PushRecord, ...]: ...

    @property
    def extractions(self) -> tuple[ExtractionRecord, ...]: ...


@dataclass(frozen=True)
class ActionCounts:
    """Tries and successes of the three actions for one group of blocks."""

    push_tries: int
    push_successes: int
    extract_tries: int
    extract_successes: int
    place_tries: int
    place_successes: int

    def rate(self, action: str) -> float:
        """Success fraction of ``"push"``, ``"extract"`` or ``"place"`` (NaN without tries)."""
        tries = getattr(self, f"{action}_tries")
        return getattr(self, f"{action}_successes") / tries if tries else float("nan")


@dataclass(frozen=True)
class Table1:
    """The paper's Table 1 counts: all blocks, side blocks (left and right) and middle blocks."""

    all: ActionCounts
    side: ActionCounts
    middle: ActionCounts


def pushed_block(record: PushRecord) -> bool:
    """Whether a push counts as a try: the finger reached its pre-contact pose (a push refused
    with ``no_access`` never touched the tower)."""
    return record.end != PushEnd.NO_ACCESS


def push_succeeded(record: PushRecord) -> bool:
    """A push succeeds when the block came out far enough to extract."""
    return record.end == PushEnd.EXTRACTABLE


def extract_succeeded(record: ExtractionRecord) -> bool:
    """An extraction succeeds when the block was pulled out clear without disturbing the tower:
    it reached its slot on top (placed, or dropped off the top after a clean pull). A
    ``tower_disturbed`` end (the perturbation rose over the whole move, pull and place together)
    counts as a failed extraction: most of the disturbance comes from pulling."""
    return record.end == ExtractionEnd.PLACED or (record.end == ExtractionEnd.DROPPED and record.slot is not None)


def place_succeeded(record: ExtractionRecord) -> bool:
    """A place succeeds when the block ended on top in its slot without damage."""
    return record.end == ExtractionEnd.PLACED


def _counts(pushes: list[PushRecord], extractions: list[ExtractionRecord]) -> ActionCounts:
    tried = [p for p in pushes if pushed_block(p)]
    extracted = [e for e in extractions if extract_succeeded(e)]
    return ActionCounts(
        push_tries=len(tried),
        push_successes=sum(push_succeeded(p) for p in tried),
        extract_tries=len(extractions),
        extract_successes=len(extracted),
        place_tries=len(extracted),
        place_successes=sum(place_succeeded(e) for e in extracted),
    )


def table1_counts(runs: Sequence[PlayedTower]) -> Table1:
    """Table 1 counts over games or exploration runs (anything with pushes and extractions)."""
    pushes = [p for r in runs for p in r.pushes]
    extractions = [e for r in runs for e in r.extractions]
    middle = int(Position.MIDDLE)
    return Table1(
        all=_counts(pushes, extractions),
        side=_counts([p for p in pushes if p.position != middle], [e for e in extractions if e.position != middle]),
        middle=_counts([p for p in pushes if p.position == middle], [e for e in extractions if e.position == middle]),
    )
