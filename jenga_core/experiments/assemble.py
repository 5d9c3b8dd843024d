"""A cell folder's learning curve (:mod:`jenga_core.experiments.cells`): once every cell of the
grid has its document, ``curve.csv``, ``curve.png`` and a ``README.md`` with the paper's
comparison, from the documents alone (no database), refusing documents of mixed fingerprints;
and the folder's curve imported into a trial database as an evaluation run."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from jenga_core.experiments.cells import GRID_FILE, CellDocument, CellFolder, CellFolderError
from jenga_core.experiments.curve import Curve, CurvePoint, plot_curve, summarise, write_csv
from jenga_core.experiments.grid import EvaluateConfig, grid_keys
from jenga_core.files import write_text
from jenga_core.store.schema import RunKind, StepKind
from jenga_core.store.store import TrialStore


@dataclass(frozen=True)
class AssembledCurve:
    """A cell folder's curve: the curve, the documents it is of, the cells of the grid still
    missing, and the files written (``csv``, ``png``, ``readme``)."""

    curve: Curve
    preset: str | None
    fingerprint: str
    cells: int
    missing: tuple[tuple[str, int, int], ...]
    files: dict[str, Path]


def assemble(root: Path, *, partial: bool = False) -> AssembledCurve:
    """Write ``curve.csv``, ``curve.png`` and ``README.md`` of the cell folder ``root`` from its
    documents. Refuses (:class:`~jenga_core.experiments.cells.CellFolderError`) documents of
    another fingerprint than the folder's grid, and a grid with cells missing unless
    ``partial`` (the figure and the README then say how many)."""
    folder = CellFolder(root)
    grid = folder.grid()
    if grid is None:
        raise CellFolderError(f"{root} has no {GRID_FILE}: it is not a cell folder (jenga evaluate --cells {root})")
    fp, config = str(grid["fingerprint"]), EvaluateConfig.from_json(dict(grid["config"]))
    docs = folder.cells()
    foreign = [d.name for d in docs if d.fingerprint != fp]
    if foreign:
        raise CellFolderError(
            f"{len(foreign)} cells of {root} were computed as another fingerprint than the grid's {fp!r}"
            f" (first: {foreign[0]}): cells of different science are not mixed"
        )
    ceiling = folder.ceiling()
    if ceiling is None or ceiling.fingerprint != fp:
        raise CellFolderError(f"{root} has no ceiling of fingerprint {fp!r} (the first cells run writes it)")
    have = {d.key for d in docs}
    keys = grid_keys(config)
    missing = tuple(k for k in keys if k not in have)
    if missing and not partial:
        m, b, a = missing[0]
        raise CellFolderError(
            f"{len(missing)} of {len(keys)} cells are missing (first: {m}:{b}:{a}); compute them with"
            f" `jenga evaluate --preset {grid.get('preset') or 'full'} --cells {root}`, or assemble with --partial"
        )
    curve = summarise([d for d in docs if d.key in set(keys)], config, ceiling)
    done = len(keys) - len(missing)
    title = None if not missing else f"partial: {done} of {len(keys)} cells"
    preset = grid.get("preset")
    files = {
        "csv": write_csv(folder.root / "curve.csv", curve),
        "png": plot_curve(folder.root / "curve.png", curve, title),
    }
    files["readme"] = write_text(
        folder.root / "README.md", curve_readme(curve, config, preset, fp, total=len(keys), docs=docs)
    )
    return AssembledCurve(curve, preset if isinstance(preset, str) else None, fp, done, missing, files)


def curve_readme(
    curve: Curve, config: EvaluateConfig, preset: object, fp: str, *, total: int, docs: Sequence[CellDocument]
) -> str:
    """The README of a cell folder: the ceilings, per method the samples to reach 90% of the
    oracle's score and the score at 100 and 1,000 samples (95% intervals), every point, and the
    commands that computed it."""
    name = preset if isinstance(preset, str) else "custom"
    done = len({d.key for d in docs})
    status = "complete" if done == total else f"partial: {done} of {total} cells"
    hours = sum(d.seconds for d in docs) / 3600
    lines = [
        f"# The learning curve (Fig. 2B), preset `{name}`: {status}",
        "",
        f"Fingerprint `{fp}`. {config.attempts} attempt{'s' if config.attempts > 1 else ''}; every cell plays the same"
        f" {len(curve.test_tower_seeds)} unseen test towers (seeds {list(curve.test_tower_seeds)}),"
        f" whole games{'' if config.max_pushes is None else f' of at most {config.max_pushes} pushes'}."
        f" The cells took {hours:.1f} core-hours.",
        "",
        f"Ceilings: the static expected maximum {curve.expected_max:.2f} (movable playable blocks);"
        f" the oracle (perfect knowledge, the same game) {curve.oracle_max:.2f}.",
        "",
        "| method | samples to 90% of the oracle's | at 100 samples [95%] | at 1,000 samples [95%] |",
        "|---|---|---|---|",
    ]
    for method in config.methods:
        reach = curve.samples_to_90_oracle.get(method)
        at = {p.budget: p for p in curve.of(method)}
        lines.append(
            f"| {method} | {'not reached' if reach is None else f'{reach:,}'} | {_point(at.get(100))}"
            f" | {_point(at.get(1000))} |"
        )
    lines += [
        "",
        "Every point (mean over attempts, 95% interval):",
        "",
        "| method | samples | attempts | mean [95%] | of the static max | of the oracle's |",
        "|---|---|---|---|---|---|",
    ]
    for method in config.methods:
        for p in curve.of(method):
            of_max = p.mean / curve.expected_max if curve.expected_max > 0 else math.nan
            of_oracle = p.mean / curve.oracle_max if curve.oracle_max > 0 else math.nan
            lines.append(f"| {method} | {p.budget:,} | {p.attempts} | {_point(p)} | {of_max:.1%} | {of_oracle:.1%} |")
    lines += [
        "",
        "![the learning curve](curve.png)",
        "",
        "Files: `curve.csv` (one row a point), `curve.png`, `ceiling.json` (per test tower), `grid.json` and"
        " `cells/<method>-<budget>-<attempt>.json` (one a cell).",
        "",
        "Computed and checked with:",
        "",
        "```",
        f"nice jenga evaluate --preset {name} --cells <this folder>     # the cells this folder lacks",
        f"jenga evaluate --preset {name} --cell hma:100:0 --json        # one cell again: the same scores",
        "jenga evaluate --assemble <this folder>                      # this README, curve.csv and curve.png",
        "```",
        "",
    ]
    return "\n".join(lines)


def _point(p: CurvePoint | None) -> str:
    if p is None:
        return "not computed"
    if not math.isfinite(p.ci_low):
        return f"{p.mean:.2f} (1 attempt)"
    return f"{p.mean:.2f} [{p.ci_low:.2f}, {p.ci_high:.2f}]"


SHIPPED_COMMAND = "evaluate/shipped"
"""The ``command`` parameter of an evaluation run imported from a cell folder."""


def import_curve(store: TrialStore, root: Path, code_version: str = "unknown") -> int | None:
    """Record the cell folder ``root``'s curve (complete or not) as a finished evaluation run, so
    the dashboard shows it beside a user's own: metrics ``score/<method>`` at step = budget,
    ``expected_max`` and ``oracle_max``, and the folder's ``curve.png``, ``curve.csv`` and
    ``README.md`` as artifacts when it has them. Returns the run's id; None when the folder has
    no cells, or a run of this folder with the same fingerprint and cells exists already (so a
    lab imports it once, and again when the folder gains cells)."""
    folder = CellFolder(root)
    grid = folder.grid()
    ceiling = folder.ceiling()
    docs = folder.cells()
    if grid is None or not docs:
        return None
    fp, config = str(grid["fingerprint"]), EvaluateConfig.from_json(dict(grid["config"]))
    docs = [d for d in docs if d.fingerprint == fp]
    keys = grid_keys(config)
    params = {
        "command": SHIPPED_COMMAND,
        "folder": str(Path(root).resolve()),
        "fingerprint": fp,
        "cells": len(docs),
    }
    if store.list_runs(kind=RunKind.EVALUATION, params=params, limit=1):
        return None
    params |= {"preset": grid.get("preset"), "grid_cells": len(keys), "config": grid["config"]}
    run_id = store.open_run(RunKind.EVALUATION, params, seed=config.seed, code_version=code_version)
    with store.closing(run_id):
        curve = summarise(docs, config, ceiling if ceiling is not None and ceiling.fingerprint == fp else None)
        for p in curve.points:
            store.log_metric(run_id, f"score/{p.method}", p.mean, p.budget, StepKind.ITERATION)
        for name, value in (("expected_max", curve.expected_max), ("oracle_max", curve.oracle_max)):
            if math.isfinite(value):
                store.log_metric(run_id, name, value, 0, StepKind.ITERATION)
        shown = (("evaluation/png", "curve.png"), ("evaluation/csv", "curve.csv"), ("evaluation/readme", "README.md"))
        for kind, name in shown:
            path = Path(root) / name
            if path.is_file():
                store.add_model_artifact(run_id, kind, path, {"cells": len(docs)})
    return run_id
