"""The learning curve's cells as files: one small JSON document a finished cell, so that a grid too
long for one stretch of work fills up run after run and is kept in the repository.

A cell folder (for example ``data/evaluations/full``) holds:

- ``grid.json``: the preset and its config, and the fingerprint every document of the folder has;
- ``ceiling.json``: the test towers, each one's static expected maximum and the oracle's score
  on it (the two ceilings of the curve);
- ``cells/<method>-<budget>-<attempt>.json``: one :class:`CellDocument` a finished cell, written
  atomically as soon as it ends.

The fingerprint names what computed a document: :data:`jenga_core.SCIENCE_VERSION`, the hash of
the preset's config (without the methods and attempts it runs, which choose cells but change
none) and the exact MuJoCo version. Documents of different fingerprints are never mixed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from jenga_core import SCIENCE_VERSION
from jenga_core.files import write_text

GRID_FILE = "grid.json"
CEILING_FILE = "ceiling.json"
CELLS_DIR = "cells"
CELL_PARTS = ("method", "budget", "attempt")
"""The colon-separated parts of a cell's spec, in order (``hma:100:3``)."""

CHOOSING_FIELDS = ("methods", "attempts")
"""Config fields that choose which cells run but change none: left out of the config hash."""


def config_hash(config: dict[str, Any]) -> str:
    """12 hex digits of the SHA-256 of ``config`` (an ``asdict`` form) without
    :data:`CHOOSING_FIELDS`, as sorted JSON."""
    kept = {k: v for k, v in config.items() if k not in CHOOSING_FIELDS}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:12]


def fingerprint(config: dict[str, Any], mujoco_version: str) -> str:
    """``science <version> / config <hash> / mujoco <version>``: what a cell's numbers depend on."""
    return f"science {SCIENCE_VERSION} / config {config_hash(config)} / mujoco {mujoco_version}"


class CellFolderError(ValueError):
    """A cell folder that cannot be used as asked: another fingerprint, a broken document."""


@dataclass(frozen=True)
class CellDocument:
    """One finished cell: ``method`` learnt from ``samples`` samples (its ``budget``; PPO: what it
    used) of attempt ``attempt``, then played the test towers. Per test tower, in the ceiling's
    order: ``scores`` (consecutive extractions), ``expected_max``, ``placed`` (blocks placed on
    top) and ``terminations`` (how the game ended). ``seconds``: learning and playing together
    (``fit_seconds`` of them learning); ``commit``: the code version that computed it."""

    method: str
    budget: int
    attempt: int
    scores: tuple[int, ...]
    expected_max: tuple[int, ...]
    placed: tuple[int, ...]
    terminations: tuple[str, ...]
    samples: int
    seconds: float
    fit_seconds: float
    fingerprint: str
    commit: str

    @property
    def key(self) -> tuple[str, int, int]:
        return self.method, self.budget, self.attempt

    @property
    def name(self) -> str:
        return cell_name(self.method, self.budget, self.attempt)

    @property
    def score(self) -> float:
        """Mean consecutive extractions over the test towers."""
        return sum(self.scores) / len(self.scores)

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> CellDocument:
        try:
            return cls(
                method=str(d["method"]),
                budget=int(d["budget"]),
                attempt=int(d["attempt"]),
                scores=tuple(int(x) for x in d["scores"]),
                expected_max=tuple(int(x) for x in d["expected_max"]),
                placed=tuple(int(x) for x in d["placed"]),
                terminations=tuple(str(x) for x in d["terminations"]),
                samples=int(d["samples"]),
                seconds=float(d["seconds"]),
                fit_seconds=float(d.get("fit_seconds", float("nan"))),
                fingerprint=str(d["fingerprint"]),
                commit=str(d["commit"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CellFolderError(f"not a cell document ({exc!r})") from exc


@dataclass(frozen=True)
class Ceiling:
    """The test towers of a grid (``tower_seeds``) with, per tower, the static expected maximum
    (movable playable blocks) and the oracle's score in the game (perfect knowledge)."""

    tower_seeds: tuple[int, ...]
    expected_max: tuple[int, ...]
    oracle: tuple[int, ...]
    fingerprint: str

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Ceiling:
        try:
            return cls(
                tuple(int(x) for x in d["tower_seeds"]),
                tuple(int(x) for x in d["expected_max"]),
                tuple(int(x) for x in d["oracle"]),
                str(d["fingerprint"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CellFolderError(f"not a ceiling document ({exc!r})") from exc

    @property
    def expected_max_mean(self) -> float:
        return sum(self.expected_max) / len(self.expected_max)

    @property
    def oracle_mean(self) -> float:
        return sum(self.oracle) / len(self.oracle)


def cell_name(method: str, budget: int, attempt: int) -> str:
    return f"{method}-{budget}-{attempt}"


def parse_cell(spec: str) -> tuple[str, int, int]:
    """``"hma:100:3"`` -> ``("hma", 100, 3)``; ValueError naming the expected form otherwise."""
    parts = spec.split(":")
    if len(parts) != len(CELL_PARTS):
        raise ValueError(f"a cell is method:budget:attempt (e.g. hma:100:3), got {spec!r}")
    method, budget, attempt = parts
    try:
        return method, int(budget), int(attempt)
    except ValueError:
        raise ValueError(f"a cell's budget and attempt are integers (e.g. hma:100:3), got {spec!r}") from None


class CellFolder:
    """The files of one grid under ``root`` (see the module docstring)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    @property
    def cells_dir(self) -> Path:
        return self.root / CELLS_DIR

    def cell_path(self, method: str, budget: int, attempt: int) -> Path:
        return self.cells_dir / f"{cell_name(method, budget, attempt)}.json"

    # -- the grid ---------------------------------------------------------------------------
    def grid(self) -> dict[str, Any] | None:
        """The folder's ``grid.json`` (preset, config, fingerprint), or None before the first run."""
        return _read(self.root / GRID_FILE)

    def claim(self, preset: str | None, config: dict[str, Any], fp: str, *, widen: bool = True) -> None:
        """Make the folder the grid of ``config`` computed as ``fp``: write ``grid.json`` if it has
        none, or widen it to the methods and attempts ``config`` adds (unless ``widen`` is False,
        as for a run that checks one cell); raise :class:`CellFolderError` if it holds another
        config's or science's cells."""
        grid = self.grid()
        if grid is None:
            doc = {"preset": preset, "config": config, "fingerprint": fp}
            write_text(self.root / GRID_FILE, json.dumps(doc, indent=1) + "\n")
            return
        if grid.get("fingerprint") != fp:
            raise CellFolderError(
                f"{self.root} holds cells computed as {grid.get('fingerprint')!r}; this code computes {fp!r}"
                " (another science version, preset config or MuJoCo): give another folder"
            )
        if not widen:
            return
        old = dict(grid.get("config") or {})
        methods = [*old.get("methods", []), *(m for m in config.get("methods", []) if m not in old.get("methods", []))]
        attempts = max(int(old.get("attempts", 0)), int(config.get("attempts", 0)))
        if methods != list(old.get("methods", [])) or attempts != old.get("attempts"):
            # another run chose more of the same grid: the folder's grid is the union
            doc = {**grid, "config": {**old, "methods": methods, "attempts": attempts}}
            write_text(self.root / GRID_FILE, json.dumps(doc, indent=1) + "\n")

    # -- the ceiling --------------------------------------------------------------------------
    def ceiling(self) -> Ceiling | None:
        doc = _read(self.root / CEILING_FILE)
        return None if doc is None else Ceiling.from_json(doc)

    def write_ceiling(self, ceiling: Ceiling) -> Path:
        return write_text(self.root / CEILING_FILE, json.dumps(ceiling.to_json(), indent=1) + "\n")

    # -- cells ---------------------------------------------------------------------------------
    def cells(self) -> list[CellDocument]:
        """Every cell document of the folder, sorted by name."""
        if not self.cells_dir.is_dir():
            return []
        docs = []
        for path in sorted(self.cells_dir.glob("*.json")):
            doc = _read(path)
            if doc is None:
                continue
            try:
                docs.append(CellDocument.from_json(doc))
            except CellFolderError as exc:
                raise CellFolderError(f"{path}: {exc}") from exc
        return docs

    def cell(self, method: str, budget: int, attempt: int) -> CellDocument | None:
        doc = _read(self.cell_path(method, budget, attempt))
        return None if doc is None else CellDocument.from_json(doc)

    def write_cell(self, doc: CellDocument) -> Path:
        """Write ``doc`` whole or not at all (a crash leaves no half document)."""
        return write_text(self.cell_path(*doc.key), json.dumps(doc.to_json(), indent=1) + "\n")


def _read(path: Path) -> dict[str, Any] | None:
    try:
        text = path.read_text(encoding="utf-8")
    except (FileNotFoundError, NotADirectoryError):
        return None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CellFolderError(f"{path} is not JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise CellFolderError(f"{path} is not a JSON object")
    return doc
