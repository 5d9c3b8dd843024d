"""The robot interface: one shape for anything that can play Jenga, emulated or real.

In the style of LeRobot's robots: a driver declares what it observes and what it accepts as
feature schemas readable before it connects (:meth:`Robot.observation_features`,
:meth:`Robot.action_features`), says what it can do (:class:`Capabilities`), and then
connects, observes (:class:`RobotObservation`: a camera image, the filtered wrist force, its
own fingertip position, a time stamp), accepts motions (:class:`Motion`: a fingertip target
held for a while), and stops at once (:meth:`Robot.stop`, an emergency stop that latches).

Frames and units: world frame of the tower (z up, table top at z = 0, the tower standing at
the origin); metres, newtons, seconds; images in pixels, row 0 at the top. The contract a
driver must keep is written out in ``jenga_core/robot/README.md``.

Two optional protocols serve the game loop (:mod:`jenga_core.robot.game`): :class:`Calibrated`
(the driver knows its tower's design, its camera and its fingertip: needed to play) and
:class:`Manipulator` (it can extract a pushed-out block and place it on top: without it a game
ends at the first extractable block).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from jenga_core.primitives.records import ExtractionRecord
from jenga_core.sim.blocks import BlockId, TowerSpec
from jenga_core.sim.images import RGB_CHANNELS, RGB_NDIM

if TYPE_CHECKING:  # the interface stays importable without MuJoCo (camera.py imports it)
    from jenga_core.perception.camera import Camera

IMAGE_HEIGHT = 480
"""Rows of the standard rig camera image, pixels (the paper's camera: 640x480 RGB)."""
IMAGE_WIDTH = 640
"""Columns of the standard rig camera image, pixels."""


class RobotError(Exception):
    """Something a robot driver cannot do, with a message saying why and what to do instead."""


class NotConnectedError(RobotError):
    """A call that needs a connection (observe, send, reset, ...) before ``connect()`` or after
    ``disconnect()``."""


class EmergencyStop(RobotError):  # noqa: N818 (the interface's name for it, as on a robot's button)
    """The robot is emergency-stopped: :meth:`Robot.stop` latched and every later ``send`` or
    ``observe`` raises this until ``reset()`` (resettable drivers) or a reconnect clears it."""


@dataclass(frozen=True)
class Feature:
    """One named entry of an observation or an action: its array shape, dtype and unit.

    ``shape`` is ``()`` for a scalar; ``dtype`` a NumPy dtype name (``"uint8"``,
    ``"float64"``); ``unit`` an SI unit (``"m"``, ``"N"``, ``"s"``) or ``"pixel"``.
    """

    name: str
    shape: tuple[int, ...]
    dtype: str
    unit: str
    description: str

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"Feature.name must be an identifier, got {self.name!r}")
        if any(not isinstance(n, int) or n <= 0 for n in self.shape):
            raise ValueError(f"Feature {self.name!r}: shape must be positive ints, got {self.shape!r}")
        try:
            np.dtype(self.dtype)
        except TypeError as err:
            raise ValueError(f"Feature {self.name!r}: unknown dtype {self.dtype!r}") from err

    def check(self, value: object) -> None:
        """Raise ValueError unless ``value`` has this feature's shape and dtype (a Python
        float passes as a ``()`` float64)."""
        arr = np.asarray(value)
        if arr.shape != self.shape:
            raise ValueError(f"{self.name}: expected shape {self.shape}, got {arr.shape}")
        if arr.dtype != np.dtype(self.dtype):
            raise ValueError(f"{self.name}: expected dtype {self.dtype}, got {arr.dtype}")


def observation_schema(height: int = IMAGE_HEIGHT, width: int = IMAGE_WIDTH) -> tuple[Feature, ...]:
    """The observation features of a rig with a ``height`` x ``width`` RGB camera: the fields of
    :class:`RobotObservation`, in order."""
    return (
        Feature("image", (height, width, 3), "uint8", "pixel", "RGB camera image, row 0 at the top (None if skipped)"),
        Feature("force", (3,), "float64", "N", "low-pass filtered wrist force the probe applies, world frame"),
        Feature("finger_position", (3,), "float64", "m", "fingertip centre (the robot's own pose), world frame"),
        Feature("time", (), "float64", "s", "time stamp of the reading"),
    )


ACTION_FEATURES: tuple[Feature, ...] = (
    Feature("target", (3,), "float64", "m", "fingertip target position, world frame"),
    Feature("duration", (), "float64", "s", "how long the target is held before the next motion"),
)
"""The action features every driver accepts: the fields of :class:`Motion`."""


def _vector3(value: object, name: str) -> np.ndarray:
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class RobotObservation:
    """One reading of a robot, world frame, SI units.

    ``image`` (height, width, 3) uint8 RGB, row 0 at the top (480x640 for the standard rig), or
    None when the camera was skipped (``observe(image=False)``); ``force`` (3,) newtons, the
    low-pass filtered wrist force, the force the probe applies to what it touches; ``finger_position``
    (3,) metres, the fingertip centre as the robot measures it; ``time`` seconds, the reading's
    time stamp (simulated time for the emulator, the driver's clock for hardware). Arrays are
    stored read-only, as float64 (force, position).
    """

    image: np.ndarray | None
    force: np.ndarray
    finger_position: np.ndarray
    time: float

    def __post_init__(self) -> None:
        if self.image is not None:
            image = np.asarray(self.image)
            if image.ndim != RGB_NDIM or image.shape[2] != RGB_CHANNELS or image.shape[0] == 0 or image.shape[1] == 0:
                raise ValueError(f"image must have shape (height, width, 3), got {image.shape}")
            if image.dtype != np.uint8:
                raise ValueError(f"image must be uint8 RGB, got {image.dtype}")
            object.__setattr__(self, "image", image)
        object.__setattr__(self, "force", _vector3(self.force, "force"))
        object.__setattr__(self, "finger_position", _vector3(self.finger_position, "finger_position"))
        if not np.isfinite(self.time):
            raise ValueError(f"time must be finite, got {self.time}")
        object.__setattr__(self, "time", float(self.time))


def check_observation(observation: RobotObservation, features: tuple[Feature, ...]) -> None:
    """Raise ValueError unless ``observation`` matches ``features`` (a driver's
    :meth:`Robot.observation_features`) field by field; a None image passes."""
    for feature in features:
        value = getattr(observation, feature.name)
        if value is None and feature.name == "image":
            continue
        feature.check(value)


@dataclass(frozen=True)
class Motion:
    """Drive the fingertip to ``target`` (3,) (world frame, metres) and hold that target for
    ``duration`` seconds.

    The target is applied at once (a step in the servo set-point, not a planned path): a caller
    that wants a smooth motion ramps it with short motions, as the push primitive does, one
    physics step or a few per motion (its 1 mm samples at 80 mm/s). A driver rounds
    ``duration`` to its control period, at least one period.
    """

    target: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", _vector3(self.target, "Motion.target"))
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"Motion.duration must be a positive number of seconds, got {self.duration}")
        object.__setattr__(self, "duration", float(self.duration))


@dataclass(frozen=True)
class Capabilities:
    """What a driver can do.

    ``resettable``: :meth:`Robot.reset` rebuilds a fresh tower (an emulator; a real rig cannot);
    ``ground_truth``: the driver also implements :class:`GroundTruthSource` (exact poses, for
    scoring only, never for acting); ``real_time``: time passes at wall-clock speed (hardware,
    or an emulator paced to the wall clock).
    """

    resettable: bool
    ground_truth: bool
    real_time: bool


@runtime_checkable
class Robot(Protocol):
    """Anything that can play: a driver.

    The schemas are class methods: readable before constructing or connecting. Between
    ``connect()`` and ``disconnect()``, ``observe``/``send``/``reset`` work; before, they raise
    :class:`NotConnectedError`. ``stop()`` may be called at any time from any thread and never
    raises; it latches: every later ``send``/``observe`` raises :class:`EmergencyStop` until
    ``reset()`` (when ``capabilities.resettable``) or a reconnect clears it, and a motion in
    progress ends within one control period. Which threads may call the other methods is the
    driver's to document (the emulated rig: the thread that connected it).
    """

    @classmethod
    def observation_features(cls) -> tuple[Feature, ...]:
        """What :meth:`observe` returns, field by field (see :func:`observation_schema`)."""
        ...

    @classmethod
    def action_features(cls) -> tuple[Feature, ...]:
        """What :meth:`send` accepts, field by field (:data:`ACTION_FEATURES`)."""
        ...

    @property
    def capabilities(self) -> Capabilities: ...

    @property
    def is_connected(self) -> bool: ...

    def connect(self) -> None:
        """Open the connection (start the emulator, open the camera and arm); clears a latched
        emergency stop. Raises :class:`RobotError` if already connected or it cannot connect."""
        ...

    def disconnect(self) -> None:
        """Release everything ``connect`` took; idempotent."""
        ...

    def observe(self, *, image: bool = True) -> RobotObservation:
        """The latest reading; ``image=False`` skips the camera (a fast force and pose reading)."""
        ...

    def send(self, motion: Motion) -> None:
        """Carry out ``motion``; returns once its duration has passed (simulated or wall time)."""
        ...

    def stop(self) -> None:
        """Emergency stop: stop applying motion now and latch (see the class docstring)."""
        ...

    def reset(self, seed: int | None = None) -> None:
        """A fresh tower (from ``seed``, or the driver's own) and a cleared stop; raises
        :class:`RobotError` unless ``capabilities.resettable``."""
        ...


@dataclass(frozen=True)
class GroundTruth:
    """The exact state of an emulated rig, for scoring and training data only.

    ``block_positions`` (n_blocks, 3) metres, block centres, world frame, layer-major
    (``BlockId.index``); ``block_quaternions`` (n_blocks, 4) (w, x, y, z); ``block_yaws``
    (n_blocks,) radians; ``finger_position`` (3,) metres; ``force`` (3,) newtons, the wrist
    force without noise or filter; ``time`` seconds; ``segmentation`` (height, width) int32,
    the block index seen at each pixel of the camera image, -1 for anything else, or None when
    not asked for.
    """

    block_positions: np.ndarray
    block_quaternions: np.ndarray
    block_yaws: np.ndarray
    finger_position: np.ndarray
    force: np.ndarray
    time: float
    segmentation: np.ndarray | None


@runtime_checkable
class GroundTruthSource(Protocol):
    """A driver with ``capabilities.ground_truth``: it can also tell the exact state."""

    def truth(self, *, segmentation: bool = True) -> GroundTruth:
        """The exact state now; ``segmentation`` renders the instance masks of the camera image."""
        ...


@dataclass(frozen=True, eq=False)
class RigCalibration:
    """What a game must know of a rig to aim its pushes and read its camera.

    ``spec``: the tower's design (every block's size, the side gap, the layer order), standing at
    the world origin as built (even layers along x); ``camera``: the pinhole model of the images
    :meth:`Robot.observe` returns (pose in the world frame, field of view, image size);
    ``finger_radius``: the fingertip sphere's radius, metres; ``park`` (3,): where the fingertip
    waits between games, world frame, metres, clear of the tower.
    """

    spec: TowerSpec
    camera: Camera
    finger_radius: float
    park: np.ndarray

    def __post_init__(self) -> None:
        if not (np.isfinite(self.finger_radius) and self.finger_radius > 0):
            raise ValueError(f"RigCalibration.finger_radius must be > 0 m, got {self.finger_radius}")
        object.__setattr__(self, "park", _vector3(self.park, "RigCalibration.park"))


@runtime_checkable
class Calibrated(Protocol):
    """A driver that can describe its set-up (every driver that plays games)."""

    def calibration(self) -> RigCalibration:
        """The rig's calibration for the tower standing now (valid while connected)."""
        ...


@runtime_checkable
class FilteredForceSensor(Protocol):
    """A driver that names the low-pass filter its force readings pass through."""

    def force_filter_cutoff(self) -> float:
        """The cut-off (Hz) of the first-order low-pass filter between the wrist sensor and the
        ``force`` of ``observe()``; 0 when the readings are unfiltered."""
        ...


@runtime_checkable
class Manipulator(Protocol):
    """A driver with a gripper: it extracts a pushed-out block and places it on top.

    ``extract_place(block, slot)`` grasps ``block`` (pushed out along its long axis past the
    game's extraction trigger) from the far side, pulls it free, carries it through free space and
    lays it in ``slot`` = ``(layer, position)`` on top of the tower (a free slot of
    :class:`~jenga_core.primitives.extract.TopLayout`: ``layer >= spec.layers``, new layers
    alternating orientation). It returns the outcome as an
    :class:`~jenga_core.primitives.records.ExtractionRecord` (``PLACED``, ``DROPPED``,
    ``TOWER_DISTURBED`` or ``NOT_EXTRACTABLE``; ``slot`` set once the block reached it). The
    fingertip is left where the caller put it. Honours the emergency stop as :meth:`Robot.send`
    does (raises :class:`EmergencyStop`, the gripper holding where it is). A slot that is not free
    is a :class:`RobotError`.
    """

    def extract_place(self, block: BlockId, slot: tuple[int, int]) -> ExtractionRecord: ...
