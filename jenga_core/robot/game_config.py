"""The settings of a robot game beyond :class:`~jenga_core.game.play.PlayConfig`.

:class:`RobotGameConfig` is what :class:`~jenga_core.robot.player.RobotPlayer` and
:func:`~jenga_core.robot.game.play_robot_game` are told beyond the push primitive and the
termination criteria: the transfer, the tracker, where the perturbation comes from, how a push
sample is sent, when a push hands over, the force filter's cut-off. It lives apart from the game so
the player can take it without importing the game that drives the player.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from jenga_core.perception.perturbation import PerturbationConfig
from jenga_core.perception.tracker import TrackerConfig
from jenga_core.robot.tower_watch import SilhouetteConfig
from jenga_core.robot.transfer import TransferConfig

MAX_HANDOVER_MARGIN = 0.01
"""Largest :attr:`RobotGameConfig.handover_margin` a game accepts, metres."""


@dataclass(frozen=True)
class RobotGameConfig:
    """What a robot game needs beyond :class:`~jenga_core.game.play.PlayConfig` (SI units)."""

    transfer: TransferConfig = field(default_factory=TransferConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    silhouette: SilhouetteConfig = field(default_factory=SilhouetteConfig)
    """The camera's toppled-tower check, for drivers without ground truth."""
    perturbation_source: Literal["camera", "truth"] = "camera"
    """Where the state's ``p`` comes from: the camera
    (:class:`~jenga_core.perception.perturbation.PerturbationEstimator`, as a real robot must) or the
    driver's ground truth plus noise (``perturbation_sd``)."""
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    """The camera's perturbation estimator."""
    perturbation_sd: float | None = None
    """Noise (metres) on the perturbation ``p`` taken from ground truth; None: the sensing layer's
    ``NoiseConfig.position_sd / sqrt(n_blocks - 1)``."""
    seed: int = 0
    """Seed of that noise."""
    reset: bool = True
    """Reset a resettable driver to the tower of ``tower_seed`` before the game."""
    park: bool = True
    """Bring the fingertip back to the park pose at the end (not after an emergency stop)."""
    motions_per_sample: int = 1
    """Motions a push sample is sent as: 1 sends the next 1 mm target at once, held for the
    sample's duration (the servo's own dynamics shape the move); more ramp the target linearly
    over that many motions of equal duration (as the sim session's push primitive ramps it every
    physics step). The force limit is checked after each (the guarded move)."""
    handover_margin: float = 0.0
    """Metres beyond the extraction trigger that the fingertip must have travelled past its
    standoff before a push hands over to extract/place (the estimated ``q_x`` must reach the
    trigger too). A push off the block's centre turns the block, so the contact point travels
    further than the block's centre, and a hand-over on the fingertip's travel alone can leave
    the block short of the gripper (jenga_core/DECISIONS.md, "Robot game settings")."""
    force_filter_cutoff: float | None = None
    """Cut-off (Hz) of the first-order low-pass filter on the driver's force readings, whose lag the
    force limit undoes (:class:`~jenga_core.robot.force_filter.LagCompensated`); None: the driver's own
    (:class:`~jenga_core.robot.interface.FilteredForceSensor`), or 0 for a driver that does not say
    (its readings taken as the force itself)."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.handover_margin) and 0.0 <= self.handover_margin <= MAX_HANDOVER_MARGIN):
            raise ValueError(
                f"RobotGameConfig.handover_margin must be 0 to {MAX_HANDOVER_MARGIN} m, got {self.handover_margin}"
            )
        if self.motions_per_sample < 1:
            raise ValueError(f"RobotGameConfig.motions_per_sample must be >= 1, got {self.motions_per_sample}")
        cutoff = self.force_filter_cutoff
        if cutoff is not None and not (np.isfinite(cutoff) and cutoff >= 0):
            raise ValueError(f"RobotGameConfig.force_filter_cutoff must be >= 0 Hz, got {cutoff}")
        if self.perturbation_source not in ("camera", "truth"):
            raise ValueError(
                f"RobotGameConfig.perturbation_source must be 'camera' or 'truth', got {self.perturbation_source!r}"
            )
        if self.perturbation_sd is not None and not (np.isfinite(self.perturbation_sd) and self.perturbation_sd >= 0):
            raise ValueError(f"RobotGameConfig.perturbation_sd must be >= 0 m, got {self.perturbation_sd}")
