"""Robot drivers found by name through Python entry points (group ``"jenga.robots"``).

A lab with its own hardware ships its driver as a package of its own and registers it in that
package's ``pyproject.toml``::

    [project.entry-points."jenga.robots"]
    my_rig = "my_lab_rig.driver:MyRig"

Once the package is installed, ``load_driver("my_rig")`` returns the class, and the server,
the game loop and the dashboard use it unchanged. The lab's own emulated rig is registered
the same way (``emulated = "jenga_core.robot.emulated:EmulatedRig"``).
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Iterable
from importlib.metadata import EntryPoint

from jenga_core.robot.interface import RobotError

ENTRY_POINT_GROUP = "jenga.robots"
"""The entry-point group drivers register under."""

_REQUIRED = (
    "observation_features",
    "action_features",
    "capabilities",
    "is_connected",
    "connect",
    "disconnect",
    "observe",
    "send",
    "stop",
    "reset",
)


class DriverNotFoundError(RobotError, LookupError):
    """No driver is registered under the name asked for."""


def _group(entry_points: Iterable[EntryPoint] | None) -> list[EntryPoint]:
    if entry_points is None:
        return list(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))
    return [ep for ep in entry_points if ep.group == ENTRY_POINT_GROUP]


def available_drivers(entry_points: Iterable[EntryPoint] | None = None) -> dict[str, str]:
    """Registered drivers: name -> ``"module:Class"``, sorted by name.

    ``entry_points`` replaces the installed entry points (for tests); only those of group
    :data:`ENTRY_POINT_GROUP` count. A name registered twice with different targets is an
    error (two packages claim it).
    """
    found: dict[str, str] = {}
    for ep in _group(entry_points):
        if ep.name in found and found[ep.name] != ep.value:
            raise RobotError(
                f"robot driver {ep.name!r} is registered twice ({found[ep.name]} and {ep.value}); "
                "uninstall one of the packages"
            )
        found[ep.name] = ep.value
    return dict(sorted(found.items()))


def load_driver(name: str, entry_points: Iterable[EntryPoint] | None = None) -> type:
    """The driver class registered as ``name`` (imported now).

    Raises :class:`DriverNotFoundError` listing the known names if there is none, and
    :class:`RobotError` if it cannot be imported or is not a class with the :class:`Robot`
    methods. ``entry_points`` as in :func:`available_drivers`.
    """
    eps = _group(entry_points)
    known = available_drivers(eps)
    if name not in known:
        listing = ", ".join(known) if known else "none"
        raise DriverNotFoundError(
            f"no robot driver named {name!r}; known drivers: {listing} "
            f"(a driver registers an entry point in group {ENTRY_POINT_GROUP!r})"
        )
    ep = next(ep for ep in eps if ep.name == name)
    try:
        driver = ep.load()
    except (ImportError, AttributeError) as err:
        raise RobotError(f"robot driver {name!r} ({ep.value}) cannot be imported: {err}") from err
    if not isinstance(driver, type):
        raise RobotError(f"robot driver {name!r} ({ep.value}) is not a class but {type(driver).__name__}")
    missing = [attr for attr in _REQUIRED if not hasattr(driver, attr)]
    if missing:
        raise RobotError(f"robot driver {name!r} ({ep.value}) lacks the Robot members {', '.join(missing)}")
    return driver
