from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

from jenga_core.robot.emulated import EmulatedRig
from jenga_core.robot.interface import RobotError
from jenga_core.robot.registry import ENTRY_POINT_GROUP, DriverNotFoundError, available_drivers, load_driver


def _ep(name: str, value: str, group: str = ENTRY_POINT_GROUP) -> EntryPoint:
    return EntryPoint(name=name, value=value, group=group)


FAKE = [
    _ep("emulated", "jenga_core.robot.emulated:EmulatedRig"),
    _ep("lab_arm", "no_such_lab_package.driver:Arm"),
    _ep("constant", "jenga_core.robot.interface:IMAGE_WIDTH"),
    _ep("half", "jenga_core.robot.interface:Feature"),
    _ep("elsewhere", "jenga_core.robot.emulated:EmulatedRig", group="other.plugins"),
]


def test_available_drivers_lists_the_group_by_name() -> None:
    found = available_drivers(FAKE)
    assert found == {
        "constant": "jenga_core.robot.interface:IMAGE_WIDTH",
        "emulated": "jenga_core.robot.emulated:EmulatedRig",
        "half": "jenga_core.robot.interface:Feature",
        "lab_arm": "no_such_lab_package.driver:Arm",
    }
    assert available_drivers([]) == {}


def test_load_driver_returns_the_registered_class() -> None:
    assert load_driver("emulated", FAKE) is EmulatedRig


def test_an_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(DriverNotFoundError, match="no robot driver named 'ur5'; known drivers: constant, emulated"):
        load_driver("ur5", FAKE)
    with pytest.raises(LookupError, match="known drivers: none"):
        load_driver("emulated", [])
    with pytest.raises(DriverNotFoundError):
        load_driver("elsewhere", FAKE)  # another group's entry point is not a driver


def test_broken_registrations_say_what_is_wrong() -> None:
    with pytest.raises(RobotError, match=r"'lab_arm'.*cannot be imported"):
        load_driver("lab_arm", FAKE)
    with pytest.raises(RobotError, match="not a class but int"):
        load_driver("constant", FAKE)
    with pytest.raises(RobotError, match="lacks the Robot members observation_features"):
        load_driver("half", FAKE)
    clash = [*FAKE, _ep("emulated", "someone_else.rig:Rig")]
    with pytest.raises(RobotError, match="registered twice"):
        available_drivers(clash)


def test_the_installed_emulated_entry_point_loads_the_rig() -> None:
    if "emulated" not in available_drivers():
        pytest.skip(
            "the 'emulated' entry point of group jenga.robots is not installed (pip install -e . after pyproject)"
        )
    assert load_driver("emulated") is EmulatedRig
