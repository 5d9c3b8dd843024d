"""Contact and solver settings for the tower simulation.

Stacking 54 wooden blocks whose heights differ by tenths of a millimetre needs stiff contacts:
a block is loose only when the layer above rests on its neighbours, and soft-contact
penetration of the same order as the height spread hides that (jenga_core/DECISIONS.md, "Tower
physics settings"). These settings are the ones measured to keep the tower standing and the
loose fraction near the real tower's; change them only with ``jenga tower stats`` at hand.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo solver and contact parameters (SI units; times in seconds)."""

    timestep: float = 0.002
    solref_timeconst: float = 0.004
    """Contact time constant; MuJoCo raises anything under 2 timesteps to 2 timesteps."""
    solref_dampratio: float = 1.0
    solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.0001, 0.5, 2.0)
    """(dmin, dmax, width, midpoint, power): impedance rises from dmin to dmax over ``width``
    metres of penetration. dmax near 1 is what keeps penetration far below the height spread."""
    impratio: float = 3.0
    """Friction-to-normal impedance ratio of the elliptic cones: high enough that a standing tower
    does not drift, low enough that Newton converges in few iterations (how 3 was chosen:
    jenga_core/DECISIONS.md, "Tower physics settings")."""
    noslip_iterations: int = 10
    """Noslip post-processing of friction while the tower stands alone: without it, soft
    friction lets a standing tower creep over seconds (DECISIONS.md, "Tower physics settings")."""
    noslip_tolerance: float = 1e-10
    motion_noslip_iterations: int = 0
    """Noslip iterations while the tower is acted on or settling (pushes, grasps, the settle
    after construction or a placement: ``TowerSim.in_motion``). Noslip costs about 40% of a
    step once things move; its job, stopping a tower left alone from creeping over seconds,
    is not what decides a push, and creep over a 1 to 2 s push is hundredths of a
    millimetre. Set it equal to ``noslip_iterations`` for one setting throughout."""
    condim: int = 3
    iterations: int = 100
    tolerance: float = 1e-8
    ls_iterations: int = 50
    ccd_iterations: int = 35
    ccd_tolerance: float = 1e-6
    max_penetration: float = 0.003
    """A contact deeper than this (metres) is a narrow-phase failure, not physics: once in
    some hundreds of simulated seconds, convex mesh-mesh collision between two resting blocks
    returns a 25 mm deep contact with a sideways normal, which shoots a block out of the
    tower. Steps that meet one are repaired (see ``TowerSim.step``)."""
    ls_tolerance: float = 0.01
    max_speed: float = 1000.0
    """A speed above this (m/s, any block or the probe) is the simulation running away. Far above
    real motion (6 explored towers with drops and topples: 2.2 m/s at most) and above the
    harmless one-step contact spikes of a grasp (55 m/s seen in a game); a block flung off more
    slowly is caught by ``max_distance`` a step or two later."""
    max_spin: float = 10000.0
    """An angular speed above this (rad/s) is the simulation running away (a dropped block spun at
    up to 105)."""
    max_distance: float = 2.0
    """A block this far (metres) from the tower's axis, or any coordinate this large, has been
    flung off by an instability (a toppled tower's blocks land within half a metre)."""
    sleep: bool = True
    """Let a resting tower sleep (MuJoCo's sleeping islands, ``mjENBL_SLEEP``) where the game waits
    for it to settle (``TowerSim.resting``): a sleeping tree is not integrated and its contacts are
    not solved, so a tower at rest steps many times faster (``jenga bench sim``). Pushes, grasps
    and the tower left alone (``jenga tower stats``' drift check) always run awake."""
    sleep_tolerance: float = 0.001
    """Speed (MuJoCo's units: m/s and rad/s of a tree's degrees of freedom) under which a tree may
    fall asleep (MuJoCo's default)."""
    block_friction: float = 0.4
    """Wood on wood, sliding."""
    finger_friction: float = 0.42
    """PLA finger on wood (the paper's 0.35 to 0.5, 0.42 used)."""
    table_friction: float = 0.5
