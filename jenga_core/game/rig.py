"""What a game plays on: the tower in front of a robot, behind one small protocol.

The game loop (:class:`jenga_core.game.play.GameLoop`) sequences the primitives and watches the
tower; a :class:`GameRig` carries them out. :class:`~jenga_core.game.sim_rig.SimRig` is a
simulated tower stepped directly; :class:`~jenga_core.robot.game.RobotRig` is a robot driver's
tower, seen and felt through its sensors. Everything the loop does (settling, the termination
check, the hand-over to extract/place, the oracle's look-ahead) reaches both.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from jenga_core.game.termination import Termination
from jenga_core.primitives.push import PushPolicy, PushTap
from jenga_core.primitives.records import ExtractionRecord, PushRecord
from jenga_core.sim.blocks import BlockId, TowerSpec


class GameRig(Protocol):
    """The primitives and the tower's watch a game needs (SI units, the rig's own frames)."""

    @property
    def spec(self) -> TowerSpec:
        """The tower's design: its layers and blocks."""
        ...

    @property
    def time(self) -> float:
        """The rig's clock, seconds (simulated time, or the robot's)."""
        ...

    def push(
        self, block: BlockId, policy: PushPolicy, *, extract_displacement: float, tap: PushTap | None
    ) -> PushRecord:
        """Push ``block`` under ``policy`` until it ends (the push primitive), the block handed over
        once it is out by ``extract_displacement`` (``PushEnd.EXTRACTABLE``)."""
        ...

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord:
        """Grasp the pushed-out ``block``, pull it free and lay it in the top ``slot``; the
        placement is judged once the tower has settled."""
        ...

    def settle(self) -> None:
        """Wait until the tower is still (every block slower than a set speed), bounded in time."""
        ...

    def check(self) -> Termination | None:
        """The termination criterion that holds for the tower now, or None."""
        ...


@runtime_checkable
class Rewindable(Protocol):
    """A rig whose whole state can be saved and brought back (a simulation): what lets a player
    with perfect knowledge try an action before taking it."""

    def mark(self) -> object:
        """The rig's state now, opaque."""
        ...

    def rewind(self, mark: object) -> None:
        """Bring back the state ``mark`` saved."""
        ...
