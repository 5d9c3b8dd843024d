"""Calibrating a driver's senses: real pushes through the emulated rig measured against its truth,
the file the robot session's games read their observation noise from, and what is refused."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jenga_core.perception.calibration import CalibrationConfig
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.robot.calibrate import DriverCalibration, emulator_blocks, measure_driver
from jenga_core.robot.emulated import EmulatedRig
from jenga_core.robot.interface import Capabilities, RobotError
from jenga_core.sim.blocks import BlockId
from tests.jenga_core.robot.conftest import RIG_SEED

QX, QY, FX, P = (STATE_FIELDS.index(n) for n in ("q_x", "q_y", "f_x", "p"))
SHIPPED = Path(__file__).resolve().parents[3] / "data" / "calibration" / "emulated.json"


@pytest.fixture(scope="module")
def measured(connected_rig: EmulatedRig) -> tuple[DriverCalibration, list[BlockId]]:
    """One loose and one stuck block of the rig's tower, pushed 8 samples each (exact masks)."""
    pushed: list[BlockId] = []
    if not connected_rig.is_connected:
        connected_rig.connect()
    calibration = measure_driver(
        connected_rig,
        None,
        towers=(RIG_SEED,),
        steps=8,
        blocks_of=lambda robot: emulator_blocks(robot, CalibrationConfig(movable=1, stuck=1)),
        driver="emulated",
        progress=pushed.append,
    )
    connected_rig.reset(RIG_SEED)
    return calibration, pushed


def test_a_calibration_measures_every_estimate_of_its_pushes(measured: tuple[DriverCalibration, list[BlockId]]) -> None:
    calibration, pushed = measured
    assert len(pushed) == 2 and len(set(pushed)) == 2
    assert calibration.pushes == 2 and calibration.towers == (RIG_SEED,) and calibration.segmenter == "exact"
    # s_0 .. s_T of each push: at least the start and one step, at most the 8 steps and the start
    assert 2 * 2 <= calibration.samples <= 2 * 9
    rms, med = np.array(calibration.rms), np.array(calibration.median_abs)
    assert np.all(np.array(calibration.observation_std) >= rms) and np.all(np.isfinite(med))
    # the rig's senses err, but by what a camera and a filtered wrist sensor err: millimetres, tenths of a newton
    assert 0 < rms[QX] < 3e-3 and 0 < rms[FX] < 0.5 and 0 < rms[P] < 0.5e-3


def test_a_calibration_file_reads_back_and_refuses_what_is_not_one(
    measured: tuple[DriverCalibration, list[BlockId]], tmp_path: Path
) -> None:
    calibration, _ = measured
    path = calibration.save(tmp_path / "cal" / "emulated.json")
    assert DriverCalibration.load(path) == calibration
    raw = json.loads(path.read_text())
    assert raw["observation_std"]["q_x"] == calibration.observation_std[QX]
    for broken, why in (
        ({**raw, "format_version": 99}, "format version"),
        ({k: v for k, v in raw.items() if k != "rms"}, "rms"),
        ({**raw, "observation_std": {**raw["observation_std"], "q_x": -1.0}}, "observation_std"),
    ):
        path.write_text(json.dumps(broken))
        with pytest.raises(ValueError, match=why):
            DriverCalibration.load(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not a driver calibration file"):
        DriverCalibration.load(path)


class _NoTruth:
    """The rig posing as a driver that does not know the ground truth."""

    def __init__(self, rig: EmulatedRig) -> None:
        self.rig = rig

    @property
    def capabilities(self) -> Capabilities:
        return replace(self.rig.capabilities, ground_truth=False)


def test_a_driver_without_ground_truth_or_steps_is_refused(connected_rig: EmulatedRig) -> None:
    with pytest.raises(RobotError, match="ground truth"):
        measure_driver(_NoTruth(connected_rig), None)  # type: ignore[arg-type]  # only its capabilities are read
    with pytest.raises(ValueError, match="steps"):
        measure_driver(connected_rig, None, steps=0)


def test_the_shipped_calibration_is_the_emulated_rigs_with_the_learned_segmenter() -> None:
    shipped = DriverCalibration.load(SHIPPED)
    assert shipped.driver == "emulated" and shipped.segmenter == "segnet"
    assert shipped.towers == (999, 998, 997) and shipped.pushes >= 15 and shipped.samples >= 200
