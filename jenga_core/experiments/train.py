"""A training run: HMA (concepts, then the BNN) on the samples of finished exploration runs."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from jenga_core.concepts.plot import plot_concepts
from jenga_core.experiments.belief_fit import fit_belief
from jenga_core.experiments.explore import MAX_SEED
from jenga_core.experiments.monitor import Monitor, QuietMonitor, check_stop
from jenga_core.game.tower_belief import FILE_NAME as BELIEF_FILE
from jenga_core.models.hma import (
    CONCEPTS_FILE,
    DYNAMICS_FILE,
    MANIFEST_FILE,
    MIN_TRAINING_SAMPLES,
    HMAModel,
    TrainConfig,
    train_hma,
)
from jenga_core.models.transitions import TransitionSet
from jenga_core.store.errors import StoreError
from jenga_core.store.schema import RunKind, RunStatus, SessionKind, StepKind
from jenga_core.store.store import TrialStore

MODEL_ARTIFACTS = (("hma/concepts", CONCEPTS_FILE), ("hma/dynamics", DYNAMICS_FILE), ("hma/manifest", MANIFEST_FILE))
"""The artifact kinds of a trained model and their files in its folder."""
BELIEF_ARTIFACT = "hma/tower_belief"
"""The artifact kind of the tower belief a training fits on the same pushes
(:mod:`jenga_core.experiments.belief_fit`), kept in the model folder."""
MAX_ITERATIONS = 1_000_000
"""Most ADVI iterations a training request may ask for (a guard), a count."""
PERCENT = 100
"""A training's progress runs from 0 to this, percent."""


@dataclass(frozen=True)
class TrainRequest:
    """Train on the exploration runs ``runs`` (None: every finished one), their first
    ``samples`` samples (None: all), with ``seed``; ``iterations`` of ADVI (None: the BNN's
    default)."""

    runs: tuple[int, ...] | None = None
    samples: int | None = None
    seed: int = 0
    iterations: int | None = None
    config: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self) -> None:
        if self.samples is not None and self.samples < MIN_TRAINING_SAMPLES:
            raise ValueError(f"samples must be at least {MIN_TRAINING_SAMPLES}, got {self.samples}")
        if self.iterations is not None and not 1 <= self.iterations <= MAX_ITERATIONS:
            raise ValueError(f"iterations must be 1 to {MAX_ITERATIONS}, got {self.iterations}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be 0 to {MAX_SEED}, got {self.seed}")

    def train_config(self) -> TrainConfig:
        dyn = replace(self.config.dynamics, seed=self.seed)
        if self.iterations is not None:
            dyn = replace(dyn, iterations=self.iterations)
        return replace(self.config, dynamics=dyn, seed=self.seed)


CONCEPTS_FIGURE = "fig3_concepts.png"
CONCEPTS_FIGURE_KIND = "figure/fig3"
"""The training's drawing of its concepts as clusters of its samples (the paper's Fig. 3),
kept beside the model and listed as this artifact kind."""


def training_data(
    store: TrialStore, runs: tuple[int, ...] | None, samples: int | None
) -> tuple[TransitionSet, list[int]]:
    """The transitions of ``runs`` (every finished exploration run when None), the first
    ``samples`` of them; raises :class:`StoreError` saying what is missing."""
    if not runs:
        found = store.list_runs(kind=RunKind.EXPLORATION, status=RunStatus.FINISHED, limit=10_000)
        ids = sorted(r.id for r in found)
    else:
        ids = list(runs)
        for rid in ids:
            info = store.get_run(rid)
            if info.kind != RunKind.EXPLORATION:
                raise StoreError(f"run {rid} is a {info.kind.value} run, not an exploration")
    if not ids:
        raise StoreError("no finished exploration run in the trial database: explore first")
    data = TransitionSet.from_store(store, ids)
    if samples is not None:
        if samples > len(data):
            raise StoreError(f"{samples} samples asked for, the runs {ids} have only {len(data)}")
        data = data.take_first(samples)
    if len(data) < MIN_TRAINING_SAMPLES:
        raise StoreError(f"the runs {ids} have {len(data)} samples: training needs at least {MIN_TRAINING_SAMPLES}")
    return data, ids


class Training:
    """Open with :meth:`open` (checks the data first: a bad request records nothing), then
    :meth:`run`; the model is saved under ``models_dir / f"run-{id}"``."""

    kind = RunKind.TRAINING
    unit = "percent"

    def __init__(self, store: TrialStore, request: TrainRequest, models_dir: Path) -> None:
        self.store = store
        self.request = request
        self.models_dir = models_dir
        self.run_id: int | None = None
        self.data: TransitionSet | None = None
        self.runs: list[int] = []

    def params(self) -> dict[str, Any]:
        return {
            "command": "train",
            "exploration_runs": self.runs,
            "samples": len(self.data) if self.data is not None else None,
            "config": asdict(self.request.train_config()),
        }

    def open(self, code_version: str = "unknown", session: SessionKind = SessionKind.SIM) -> int:
        self.data, self.runs = training_data(self.store, self.request.runs, self.request.samples)
        self.run_id = self.store.open_run(
            RunKind.TRAINING, self.params(), seed=self.request.seed, code_version=code_version, session=session
        )
        return self.run_id

    def run(self, monitor: Monitor | None = None) -> tuple[HMAModel, Any, Path]:
        """Train, save the model and list its files as the run's artifacts; returns the model,
        the :class:`~jenga_core.models.hma.TrainReport` and the model folder."""
        if self.run_id is None or self.data is None:
            raise RuntimeError("open the training before running it")
        mon = monitor or QuietMonitor()
        run_id, data = self.run_id, self.data
        mon.opened(run_id, PERCENT, self.unit)
        done = 0
        config = self.request.train_config()
        iterations = config.dynamics.iterations

        def progress(phase: str, fraction: float) -> None:
            nonlocal done
            check_stop(mon)
            # concepts take the first 10%, the BNN the rest
            now = int(10 * fraction) if phase == "concepts" else 10 + int(90 * fraction)
            if now > done:
                mon.advanced(now - done)
                done = now
                if phase == "concepts":
                    mon.phase("finding the concepts (Gaussian mixture)")
                else:
                    mon.phase(f"BNN: ADVI iteration {round(fraction * iterations):,} of {iterations:,}")

        with self.store.closing(run_id):
            model, report = train_hma(data, config, progress)
            check_stop(mon)
            folder = model.save((self.models_dir / f"run-{run_id}").resolve())
            trained_on = {"runs": self.runs, "samples": len(data)}
            for kind, name in MODEL_ARTIFACTS:
                self.store.add_model_artifact(run_id, kind, folder / name, trained_on)
            belief = fit_belief(self.store, self.runs, pushes=len(data.push_ids()))
            self.store.add_model_artifact(run_id, BELIEF_ARTIFACT, belief.save(folder / BELIEF_FILE), trained_on)
            mon.phase("drawing the concepts (Fig. 3)")
            clusters = plot_concepts(model.concepts, data.features(), folder / CONCEPTS_FIGURE)
            self.store.add_model_artifact(run_id, CONCEPTS_FIGURE_KIND, clusters, trained_on)
            diag = model.dynamics.diagnostics
            if diag is not None:
                for k in range(0, len(diag.elbo), max(1, len(diag.elbo) // 200)):
                    self.store.log_metric(run_id, "elbo", float(diag.elbo[k]), k, StepKind.ITERATION)
            for name, count in report.concept_counts.items():
                self.store.log_metric(run_id, f"samples/{name}", float(count), 0, StepKind.ITERATION)
            if done < PERCENT:
                mon.advanced(PERCENT - done)
        return model, report, folder
