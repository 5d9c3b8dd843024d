from __future__ import annotations

import numpy as np
import pytest

from jenga_core.robot.emulated import EmulatedRig, EmulatedRigConfig
from jenga_core.robot.interface import (
    ACTION_FEATURES,
    Feature,
    GroundTruthSource,
    Motion,
    NotConnectedError,
    Robot,
    RobotObservation,
    check_observation,
    observation_schema,
)

IMAGE = np.zeros((480, 640, 3), np.uint8)
ZERO = np.zeros(3)


def _observation(
    image: np.ndarray | None = IMAGE, force: np.ndarray = ZERO, finger_position: np.ndarray = ZERO, time: float = 0.0
) -> RobotObservation:
    return RobotObservation(image=image, force=force, finger_position=finger_position, time=time)


def test_schemas_are_readable_before_constructing_or_connecting() -> None:
    obs = {f.name: f for f in EmulatedRig.observation_features()}
    assert list(obs) == ["image", "force", "finger_position", "time"]
    assert obs["image"].shape == (480, 640, 3) and obs["image"].dtype == "uint8"
    assert (obs["force"].shape, obs["force"].unit) == ((3,), "N")
    assert (obs["finger_position"].shape, obs["finger_position"].unit) == ((3,), "m")
    assert (obs["time"].shape, obs["time"].unit) == ((), "s")
    assert [f.name for f in EmulatedRig.action_features()] == ["target", "duration"]
    small = {f.name: f for f in EmulatedRig.observation_features(EmulatedRigConfig(width=320, height=240))}
    assert small["image"].shape == (240, 320, 3)
    rig = EmulatedRig()
    assert not rig.is_connected
    assert rig.capabilities.resettable and rig.capabilities.ground_truth and not rig.capabilities.real_time
    assert EmulatedRig(EmulatedRigConfig(real_time=True)).capabilities.real_time


def test_the_emulated_rig_is_a_robot_and_a_ground_truth_source() -> None:
    robot: Robot = EmulatedRig()  # checked by mypy as well
    assert isinstance(robot, Robot)
    assert isinstance(robot, GroundTruthSource)
    assert not isinstance(object(), Robot)


def test_calls_before_connect_say_to_connect_first() -> None:
    rig = EmulatedRig()
    with pytest.raises(NotConnectedError, match=r"connect\(\) before observe"):
        rig.observe()
    with pytest.raises(NotConnectedError, match="connect"):
        rig.send(Motion(np.zeros(3), 0.01))
    with pytest.raises(NotConnectedError, match="connect"):
        rig.reset()
    with pytest.raises(NotConnectedError, match="connect"):
        rig.truth()
    rig.stop()  # never raises, connected or not
    rig.disconnect()  # idempotent


def test_observation_validates_shapes_and_dtypes() -> None:
    obs = _observation(force=np.array([1, 2, 3]), time=0.5)
    assert obs.force.dtype == np.float64 and obs.force.tolist() == [1.0, 2.0, 3.0]
    assert not obs.force.flags.writeable
    check_observation(obs, observation_schema())
    check_observation(_observation(image=None), observation_schema())
    with pytest.raises(ValueError, match="image must have shape"):
        _observation(image=np.zeros((480, 640), np.uint8))
    with pytest.raises(ValueError, match="uint8"):
        _observation(image=np.zeros((480, 640, 3), np.float32))
    with pytest.raises(ValueError, match=r"force must have shape \(3,\)"):
        _observation(force=np.zeros(6))
    with pytest.raises(ValueError, match="finger_position must be finite"):
        _observation(finger_position=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="time"):
        _observation(time=float("inf"))
    with pytest.raises(ValueError, match=r"expected shape \(480, 640, 3\)"):
        check_observation(_observation(image=np.zeros((240, 320, 3), np.uint8)), observation_schema())


def test_motion_and_feature_validate() -> None:
    motion = Motion(np.array([0.0, 0.1, 0.2]), 0.002)
    np.testing.assert_array_equal(motion.target, [0.0, 0.1, 0.2])
    for duration in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="duration"):
            Motion(np.zeros(3), duration)
    with pytest.raises(ValueError, match="target"):
        Motion(np.zeros(2), 0.1)
    with pytest.raises(ValueError, match="shape"):
        Feature("x", (0,), "float64", "m", "")
    with pytest.raises(ValueError, match="dtype"):
        Feature("x", (3,), "not-a-dtype", "m", "")
    with pytest.raises(ValueError, match="identifier"):
        Feature("two words", (3,), "float64", "m", "")
    ACTION_FEATURES[0].check(motion.target)
    ACTION_FEATURES[1].check(motion.duration)
    with pytest.raises(ValueError, match="dtype"):
        ACTION_FEATURES[0].check(np.zeros(3, np.float32))
