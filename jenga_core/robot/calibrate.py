"""Calibrating a robot driver's senses: the observation noise its games' inference assumes.

A robot game estimates each push state ``s_t`` from the driver's camera, filtered force and own
pose (:class:`~jenga_core.robot.game.RobotPlayer`); the concept inference must be told how far
those estimates stray from the truth. :func:`measure_driver` measures it on the calibration towers
(:data:`~jenga_core.perception.calibration.CALIBRATION_TOWERS`, neither test nor exploration
towers): each calibration block (loose and stuck ones, chosen by
:func:`~jenga_core.perception.calibration.calibration_blocks`) is pushed straight at its face
centre through the driver, as a game pushes (the same transfer, motions, force limit, tracker and
camera perturbation), on the tower rebuilt before every push, and every estimate is compared with
the driver's ground truth. So the driver must be resettable and know the truth: the emulated rig,
or a real rig fitted with a motion-capture system for the purpose.

:class:`DriverCalibration` holds the result (per-field RMS and median error, the observation
noise from them by :func:`~jenga_core.robot.perceived.measured_observation_std`) and reads and
writes it as JSON, the file a robot session's games take their observation noise from.
Errors are ``estimate - truth`` in STATE_FIELDS order, SI units (metres, radians, newtons).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from jenga_core.game.play import PlayConfig
from jenga_core.perception.calibration import CALIBRATION_TOWERS, CalibrationConfig, calibration_blocks
from jenga_core.perception.segment import Segmenter
from jenga_core.primitives.push import ConstantPush
from jenga_core.primitives.records import STATE_DIM, STATE_FIELDS
from jenga_core.robot.game_config import RobotGameConfig
from jenga_core.robot.interface import Robot, RobotError
from jenga_core.robot.perceived import measured_observation_std
from jenga_core.robot.player import RobotPlayer
from jenga_core.sim.blocks import BlockId
from jenga_core.sim.tower import TowerSim

FORMAT_VERSION = 1
"""Version of the JSON file :meth:`DriverCalibration.save` writes."""


@dataclass(frozen=True)
class DriverCalibration:
    """The measured error of a driver's state estimates.

    ``observation_std``, ``rms`` and ``median_abs`` (9,) STATE_FIELDS order, SI units; ``samples``
    the estimates compared (every push's ``s_0 .. s_T``); ``pushes`` and ``towers`` what was
    pushed; ``driver`` and ``segmenter`` the names they were measured with; ``seconds`` the wall
    time of the measurement.
    """

    observation_std: tuple[float, ...]
    rms: tuple[float, ...]
    median_abs: tuple[float, ...]
    samples: int
    pushes: int
    towers: tuple[int, ...]
    driver: str
    segmenter: str
    seconds: float

    def __post_init__(self) -> None:
        for name in ("observation_std", "rms", "median_abs"):
            values = getattr(self, name)
            if len(values) != STATE_DIM or not all(np.isfinite(v) and v >= 0 for v in values):
                raise ValueError(f"DriverCalibration.{name} needs {STATE_DIM} finite numbers >= 0, got {values}")
        if not all(v > 0 for v in self.observation_std):
            raise ValueError(f"DriverCalibration.observation_std must be > 0, got {self.observation_std}")

    @classmethod
    def of_errors(
        cls, errors: np.ndarray, *, pushes: int, towers: Sequence[int], driver: str, segmenter: str, seconds: float
    ) -> DriverCalibration:
        """The calibration of measured ``errors`` (n, 9)."""
        e = np.asarray(errors, dtype=float)
        std = measured_observation_std(e)
        return cls(
            observation_std=tuple(float(x) for x in std),
            rms=tuple(float(x) for x in np.sqrt(np.mean(e * e, axis=0))),
            median_abs=tuple(float(x) for x in np.median(np.abs(e), axis=0)),
            samples=len(e),
            pushes=pushes,
            towers=tuple(int(t) for t in towers),
            driver=driver,
            segmenter=segmenter,
            seconds=seconds,
        )

    def to_json(self) -> dict[str, Any]:
        """The file's content: the fields by name (per-field ones as ``{field: value}``), SI units."""
        per_field = {
            name: dict(zip(STATE_FIELDS, getattr(self, name), strict=True))
            for name in ("observation_std", "rms", "median_abs")
        }
        return {
            "format_version": FORMAT_VERSION,
            "units": "SI (m, rad, N)",
            **per_field,
            "samples": self.samples,
            "pushes": self.pushes,
            "towers": list(self.towers),
            "driver": self.driver,
            "segmenter": self.segmenter,
            "seconds": self.seconds,
        }

    def save(self, path: Path) -> Path:
        """Write the calibration to ``path`` (JSON; its folder made), atomically."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=2) + "\n")
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Path) -> DriverCalibration:
        """Read a file written by :meth:`save`; ValueError if it is not one or of another version."""
        try:
            raw = json.loads(Path(path).read_text())
            if raw.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"format version {raw.get('format_version')!r}, this code reads {FORMAT_VERSION}")
            per_field = {
                name: tuple(float(raw[name][f]) for f in STATE_FIELDS)
                for name in ("observation_std", "rms", "median_abs")
            }
            return cls(
                **per_field,
                samples=int(raw["samples"]),
                pushes=int(raw["pushes"]),
                towers=tuple(int(t) for t in raw["towers"]),
                driver=str(raw["driver"]),
                segmenter=str(raw["segmenter"]),
                seconds=float(raw["seconds"]),
            )
        except (OSError, KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{path}: not a driver calibration file ({exc})") from exc

    def table(self) -> str:
        """A plain-text table: field, median |error|, RMS and the observation std (mm, deg, N)."""
        lines = [f"{'field':8} {'median |e|':>11} {'rms':>9} {'std':>9}  unit"]
        for k, name in enumerate(STATE_FIELDS):
            scale, unit = (
                (np.degrees(1.0), "deg") if name == "q_theta" else (1.0, "N") if name[0] == "f" else (1e3, "mm")
            )
            lines.append(
                f"{name:8} {scale * self.median_abs[k]:11.4f} {scale * self.rms[k]:9.4f} "
                f"{scale * self.observation_std[k]:9.4f}  {unit}"
            )
        lines.append(f"{self.samples} estimates over {self.pushes} pushes of towers {list(self.towers)}")
        return "\n".join(lines)


def emulator_blocks(robot: Robot, config: CalibrationConfig | None = None) -> Sequence[BlockId]:
    """The calibration blocks of the tower the driver was just reset to, chosen on its simulation
    (a driver that has one, as the emulated rig's ``sim``)."""
    sim = getattr(robot, "sim", None)
    if not isinstance(sim, TowerSim):
        raise RobotError(f"{type(robot).__name__} has no simulation to choose calibration blocks on: give blocks_of")
    return calibration_blocks(sim, config)


def measure_driver(
    robot: Robot,
    segmenter: Segmenter | None,
    *,
    towers: Sequence[int] = CALIBRATION_TOWERS,
    steps: int = 30,
    play: PlayConfig | None = None,
    options: RobotGameConfig | None = None,
    blocks_of: Callable[[Robot], Sequence[BlockId]] = emulator_blocks,
    driver: str = "",
    segmenter_name: str = "",
    progress: Callable[[BlockId], None] | None = None,
) -> DriverCalibration:
    """Push every calibration block of each of ``towers`` through ``robot`` (connected, resettable,
    with ground truth) straight at its face centre for up to ``steps`` samples, as a game pushes
    (``play``'s push config with ``max_travel`` set from ``steps``, ``options``' senses), the
    tower rebuilt before each push, and measure the estimates against the truth. ``blocks_of``
    picks the blocks of the tower the robot was just reset to; ``progress`` is told each block
    once it is pushed."""
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if not towers:
        raise ValueError("measure_driver needs at least one calibration tower")
    caps = robot.capabilities
    if not (caps.resettable and caps.ground_truth):
        raise RobotError(
            f"{type(robot).__name__} cannot be calibrated here: it must be resettable and know the ground truth"
        )
    play = play or PlayConfig()
    push = replace(play.push, max_travel=steps * play.push.step_length)
    play = replace(play, push=push)
    options = replace(options or RobotGameConfig(), reset=False)
    t0 = time.perf_counter()
    rows: list[np.ndarray] = []
    pushes = 0
    for seed in towers:
        robot.reset(seed)
        blocks = list(blocks_of(robot))
        for block in blocks:
            robot.reset(seed)  # the same tower, rebuilt before every push
            player = RobotPlayer(robot, play, replace(options, seed=seed), segmenter)
            pushed = player.push(block, ConstantPush())
            player.park()
            errors = pushed.errors()
            if len(errors):
                rows.append(errors)
                pushes += 1
            if progress is not None:
                progress(block)
    if not rows:
        raise RobotError("no calibration push gave an estimate with its truth")
    errors = np.vstack(rows)
    return DriverCalibration.of_errors(
        errors,
        pushes=pushes,
        towers=towers,
        driver=driver or type(robot).__name__,
        segmenter=segmenter_name or ("exact" if segmenter is None else type(segmenter).__name__),
        seconds=time.perf_counter() - t0,
    )
