"""Typed records the primitives produce: one per push sample, push, and extraction.

Vectors follow the paper's notation (Materials and Methods, "Notation"):

- state ``s_t = (q, f, p, J)``, 9 numbers (:data:`STATE_FIELDS`): the pushed block's planar
  configuration ``q = (x, y, z, theta_z)`` in the *push frame*, the force ``f = (f_x, f_y)``
  the robot applies in the push frame, the tower perturbation ``p`` and the robot's planar
  pose ``J = (J_x, J_y)`` (the fingertip centre in the push frame; the paper writes
  ``(J_x, J_z)`` in its robot's frame).
- action ``a_t = (phi, w, v)`` (:data:`ACTION_FIELDS`): push heading against the push axis
  (radians), contact location across the face (metres, block frame), retract flag.

The push frame is fixed at the start of a push: origin under the block's centre on the table
top, x along the block's long axis in the direction of the push, z up (so ``q_z`` is the
block's height above the table). SI units throughout.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

STATE_FIELDS: tuple[str, ...] = ("q_x", "q_y", "q_z", "q_theta", "f_x", "f_y", "p", "J_x", "J_y")
ACTION_FIELDS: tuple[str, ...] = ("phi", "w", "v")
STATE_DIM = len(STATE_FIELDS)
ACTION_DIM = len(ACTION_FIELDS)
BATCH_NDIM = 2
"""Axes of a batch of vectors, one a row, such as states (n, :data:`STATE_DIM`): a count."""


class StateIndex(enum.IntEnum):
    """Where each field of a state vector sits (:data:`STATE_FIELDS` names them, in order):
    ``state[StateIndex.Q_X]`` is the block's displacement along the push axis, metres."""

    Q_X = 0
    Q_Y = 1
    Q_Z = 2
    Q_THETA = 3
    F_X = 4
    F_Y = 5
    P = 6
    J_X = 7
    J_Y = 8


STATE_Q = slice(StateIndex.Q_X, StateIndex.Q_THETA + 1)
"""The block's planar configuration ``q = (q_x, q_y, q_z, q_theta)`` within a state vector."""
STATE_F = slice(StateIndex.F_X, StateIndex.F_Y + 1)
"""The applied force ``f = (f_x, f_y)`` within a state vector."""
STATE_J = slice(StateIndex.J_X, StateIndex.J_Y + 1)
"""The robot's planar pose ``J = (J_x, J_y)`` within a state vector."""


class ActionIndex(enum.IntEnum):
    """Where each field of an action vector sits (:data:`ACTION_FIELDS` names them, in order)."""

    PHI = 0
    W = 1
    V = 2


RETRACT_THRESHOLD = 0.5
"""Retract flag ``v`` (``action[ActionIndex.V]``, dimensionless) at or above which an action retracts."""


class PushEnd(enum.StrEnum):
    """Why a push ended."""

    RETRACT = "retract"
    """The policy chose to retract."""
    MAX_DISTANCE = "max_distance"
    """The finger travelled the full push length (45 mm)."""
    FORCE_LIMIT = "force_limit"
    """The force at the finger passed the limit; the robot retracted by itself."""
    EXTRACTABLE = "extractable"
    """The block is out far enough to be grasped from the far side."""
    GOAL = "goal"
    """The block reached the displacement the caller asked for."""
    NO_ACCESS = "no_access"
    """The pre-contact pose was blocked (the tower has shifted into it)."""
    PERTURBATION = "perturbation"
    """The tower's perturbation rose past the push's limit (the rest of the tower was moving with
    the block); the robot retracted by itself."""
    UNGRASPABLE = "ungraspable"
    """The block reached the extraction trigger, but the gripper refused it (a game's failed push,
    not a failed extraction)."""


@dataclass(frozen=True)
class Sample:
    """One 1 mm step of a push: ``(s_t, a_t, s_{t+1})`` plus ground truth.

    ``state`` and ``next_state`` have shape (9,), ``action`` (3,). Ground truth, in the
    world frame: the block's pose after the step ``block_pose = (x, y, z, theta_z)`` (4,),
    the fingertip position (3,) and the wrist force (3,) after the step, and the simulated
    time (seconds).
    """

    step: int
    state: np.ndarray
    action: np.ndarray
    next_state: np.ndarray
    block_pose: np.ndarray
    finger_position: np.ndarray
    wrist_force: np.ndarray
    time: float


@dataclass(frozen=True)
class PushRecord:
    """One push of one block: its samples and how it ended.

    ``displacement`` is how far the block moved along the push axis (metres);
    ``max_force`` the largest in-plane force magnitude seen during the push (newtons);
    ``perturbation`` the tower perturbation at the end (metres).
    """

    layer: int
    position: int
    end: PushEnd
    samples: tuple[Sample, ...]
    displacement: float
    max_force: float
    perturbation: float
    wall_time: float = 0.0
    """Seconds it took to compute (for benchmarks)."""

    def states(self) -> np.ndarray:
        """All ``s_t``, shape (n_samples, 9)."""
        return np.array([s.state for s in self.samples]).reshape(-1, STATE_DIM)

    def actions(self) -> np.ndarray:
        """All ``a_t``, shape (n_samples, 3)."""
        return np.array([s.action for s in self.samples]).reshape(-1, ACTION_DIM)

    def next_states(self) -> np.ndarray:
        """All ``s_{t+1}``, shape (n_samples, 9)."""
        return np.array([s.next_state for s in self.samples]).reshape(-1, STATE_DIM)


class ExtractionEnd(enum.StrEnum):
    """How an extract/place attempt ended."""

    PLACED = "placed"
    DROPPED = "dropped"
    """The block slipped from the grasp or fell off the top."""
    TOWER_DISTURBED = "tower_disturbed"
    """Pulling the block out or placing it moved the rest of the tower too much."""
    NOT_EXTRACTABLE = "not_extractable"
    """The block was not out far enough, or no grasp was free."""


@dataclass(frozen=True)
class ExtractionRecord:
    """One extract/place: where the block went and how the tower took it.

    ``slot`` is (layer, position) of the top slot it was placed in; ``perturbation`` the tower
    perturbation after the tower settled (metres).
    """

    layer: int
    position: int
    end: ExtractionEnd
    slot: tuple[int, int] | None
    perturbation: float
    placement_error: float
    """Distance (metres) from the block's settled centre to its slot's centre; NaN if not placed."""
    wall_time: float = 0.0
    """Seconds it took to compute (for benchmarks)."""
