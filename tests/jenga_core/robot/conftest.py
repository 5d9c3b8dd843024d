"""One connected emulated rig for the folder's tests, reset to its settled tower before each use."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from jenga_core.robot.emulated import EmulatedRig, EmulatedRigConfig

RIG_SEED = 0


@pytest.fixture(scope="session")
def connected_rig() -> Iterator[EmulatedRig]:
    rig = EmulatedRig(EmulatedRigConfig(seed=RIG_SEED))
    rig.connect()
    yield rig
    rig.disconnect()


@pytest.fixture
def rig(connected_rig: EmulatedRig) -> Iterator[EmulatedRig]:
    """The shared rig, connected, on its settled tower of seed ``RIG_SEED``, not stopped."""
    if not connected_rig.is_connected:
        connected_rig.connect()
    connected_rig.reset(RIG_SEED)
    yield connected_rig
    if not connected_rig.is_connected:
        connected_rig.connect()
    connected_rig.reset(RIG_SEED)
