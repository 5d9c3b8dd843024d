"""How a robot session's games play, from the settings: the ``PlayRequest`` fields the server's
games route and ``jenga play --robot`` both use."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from jenga_core.robot.calibrate import DriverCalibration
from jenga_core.robot.game_config import RobotGameConfig
from server.settings import Settings

ROBOT_MOTIONS_PER_SAMPLE = 6
"""A robot session's push sample goes to the driver as this many motions, the 1 mm target ramped
over them (as the push primitive ramps it every physics step): one jump a sample makes the
fingertip stop and go, and its filtered force then errs about 0.13 N (median) against 0.03 N."""


ROBOT_HANDOVER_MARGIN = 0.003
"""A robot session hands a block to the gripper once the fingertip is this far past the trigger
(``RobotGameConfig.handover_margin``): the 3.1 mm by which the fingertip outran the block's centre
on the push that ended tower 1003's robot game (an off-centre push turns the block)."""


def robot_game_config() -> RobotGameConfig:
    """How a robot session's games move and sense through a driver (and ``jenga calibrate``'s pushes)."""
    return RobotGameConfig(motions_per_sample=ROBOT_MOTIONS_PER_SAMPLE, handover_margin=ROBOT_HANDOVER_MARGIN)


def calibration_file(settings: Settings, driver: str) -> Path:
    """Where driver ``driver``'s measured observation noise lives (``jenga calibrate`` writes it)."""
    return settings.robot_calibration_dir / f"{driver}.json"


def robot_play_fields(settings: Settings, driver: str | None = None) -> dict[str, Any]:
    """How a robot session's games play (``PlayRequest`` fields): through the robot driver
    (``JENGA_ROBOT_DRIVER``), or with ``JENGA_ROBOT_OBSERVATION=perception`` the same senses on the
    simulation, both segmented by the learned network when its weights file is there (else the
    classical baseline); or, with ``noise``, the true states plus Gaussian noise. ``driver``: play
    through that driver whatever the settings say (``jenga play --robot NAME``). Through a driver,
    the inference assumes the driver's calibrated observation noise (:func:`calibration_file`)
    where it has been measured, else the perception path's (``PERCEIVED_OBSERVATION_STD``).
    A corrupt calibration file raises ValueError."""
    if driver is None and settings.robot_observation == "noise":
        return {"noise": True}
    how: dict[str, Any] = {"perception": True}
    if driver is not None or settings.robot_observation == "driver":
        name = driver or settings.robot_driver
        how = {"driver": name, "robot_game": robot_game_config()}
        calibration = calibration_file(settings, name)
        if calibration.is_file():
            how["observation_std"] = DriverCalibration.load(calibration).observation_std
    return how | robot_segmenter(settings)


def robot_segmenter(settings: Settings) -> dict[str, Any]:
    """The segmenter robot sessions see with (``PlayRequest`` fields): the learned network when its
    weights file is there, else the classical baseline."""
    weights = settings.perception_weights
    if weights.is_file():
        return {"segmenter": "segnet", "segmenter_weights": weights}
    return {"segmenter": "classical"}
