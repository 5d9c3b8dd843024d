"""The clustering features of the paper: x_t = {q, dq, f, df, J, a}.

From a transition ``(s_t, a_t, s_{t+1})`` (layouts of :mod:`jenga_core.primitives.records`):
the block's configuration after the step ``q = (x, y, z, theta_z)`` (push frame), its change
over the step ``dq``, the force after the step ``f = (f_x, f_y)`` and its change ``df``, the
robot's pose ``J = (J_x, J_y)`` and the action ``a = (phi, w, v)``. Angles are turned into
distances with the block's radius of gyration (the paper's convention).

:func:`concept_features` returns them in SI units (metres, newtons, radians);
:class:`FeatureScale` gives each group the characteristic size the mixture sees it in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jenga_core.primitives.records import ACTION_DIM, STATE_DIM, STATE_F, STATE_J, STATE_Q
from jenga_core.sim.tower import RADIUS_OF_GYRATION

FEATURE_FIELDS: tuple[str, ...] = (
    "q_x", "q_y", "q_z", "q_theta",
    "dq_x", "dq_y", "dq_z", "dq_theta",
    "f_x", "f_y",
    "df_x", "df_y",
    "J_x", "J_y",
    "a_phi", "a_w", "a_v",
)  # fmt: skip
"""Names of the columns of :func:`concept_features`, in order (``q_theta``/``dq_theta`` in
metres: the angle times the radius of gyration)."""

FEATURE_DIM = len(FEATURE_FIELDS)


def feature_index(name: str) -> int:
    """The column of feature ``name`` (one of :data:`FEATURE_FIELDS`)."""
    return FEATURE_FIELDS.index(name)


def concept_features(states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> np.ndarray:
    """Features x_t of n transitions, shape (n, 17), SI units (see :data:`FEATURE_FIELDS`).

    ``states`` and ``next_states`` (n, 9), ``actions`` (n, 3).
    """
    s = np.atleast_2d(np.asarray(states, dtype=float))
    a = np.atleast_2d(np.asarray(actions, dtype=float))
    s1 = np.atleast_2d(np.asarray(next_states, dtype=float))
    n = len(s)
    if s.shape != (n, STATE_DIM) or s1.shape != (n, STATE_DIM) or a.shape != (n, ACTION_DIM):
        raise ValueError(
            f"expected states (n, {STATE_DIM}), actions (n, {ACTION_DIM}), next_states (n, {STATE_DIM}); "
            f"got {s.shape}, {a.shape}, {s1.shape}"
        )
    rot = np.array([1.0, 1.0, 1.0, RADIUS_OF_GYRATION])
    q_before, q_after = s[:, STATE_Q] * rot, s1[:, STATE_Q] * rot
    f_before, f_after = s[:, STATE_F], s1[:, STATE_F]
    return np.hstack([q_after, q_after - q_before, f_after, f_after - f_before, s1[:, STATE_J], a])


@dataclass(frozen=True)
class FeatureScale:
    """The characteristic size of each feature group, SI units: the mixture sees a feature
    divided by its scale. One unit is what separates behaviours over one 1 mm sample: a
    block's motion over a sample in millimetres, its force in thirds of a newton (the force
    limit is 1.2 N), positions along a push in decimetres (a push spans 0.45 dm; the paper's
    Fig. 3 plots depth in dm), the heading in radians and the contact location in centimetres.
    """

    position: float = 0.1
    """q and J, metres."""
    motion: float = 0.001
    """dq, metres per sample."""
    force: float = 1.0 / 3.0
    """f and df, newtons."""
    heading: float = 1.0
    """a_phi, radians."""
    contact: float = 0.01
    """a_w, metres."""
    retract: float = 1.0
    """a_v, the retract flag."""

    def __post_init__(self) -> None:
        for name in ("position", "motion", "force", "heading", "contact", "retract"):
            if not getattr(self, name) > 0:
                raise ValueError(f"FeatureScale.{name} must be > 0, got {getattr(self, name)}")

    def vector(self) -> np.ndarray:
        """The scale of every column of :func:`concept_features`, shape (17,)."""
        return np.array(
            [self.position] * 4 + [self.motion] * 4 + [self.force] * 4 + [self.position] * 2
            + [self.heading, self.contact, self.retract]
        )  # fmt: skip
