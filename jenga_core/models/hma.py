"""The HMA model: the learned concepts and the physics model over them, trained together.

Training (:func:`train_hma`) follows the paper's top-down, bottom-up order: concepts first,
from exploration samples (Dirichlet-process mixture, :mod:`jenga_core.concepts`), then every
transition is labelled with its concept and the Bayesian neural network is fitted on
``(s_t, a_t, c_t) -> s_{t+1}``. A trained model is a folder: ``concepts.json``,
``dynamics.npz`` and ``manifest.json`` (what it was trained on, with what, how long it took).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from jenga_core.concepts.clustering import MIN_CONCEPT_SAMPLES, ConceptConfig, ConceptSet
from jenga_core.concepts.concept import Concept
from jenga_core.concepts.consistency import ConsistencyReport, learn_concepts
from jenga_core.files import staged_folder, write_text
from jenga_core.models.bnn import BayesianNN, BNNConfig
from jenga_core.models.transitions import TransitionSet

FORMAT_VERSION = 1
CONCEPTS_FILE = "concepts.json"
DYNAMICS_FILE = "dynamics.npz"
MANIFEST_FILE = "manifest.json"
MIN_TRAINING_SAMPLES = MIN_CONCEPT_SAMPLES
"""Fewest exploration samples HMA trains on: as few as its concepts are learnt from, a count."""


@dataclass(frozen=True)
class TrainConfig:
    """How an HMA model is trained from exploration samples."""

    concepts: ConceptConfig = field(default_factory=ConceptConfig)
    concept_repeats: int = 10
    """Fresh draws of the mixture (the paper's consistency check); the first that finds all
    four concepts is used."""
    dynamics: BNNConfig = field(default_factory=BNNConfig)
    seed: int = 0
    """Seeds the concept draws and the BNN (it replaces ``dynamics.seed``)."""

    def __post_init__(self) -> None:
        if self.concept_repeats < 1:
            raise ValueError(f"TrainConfig.concept_repeats must be >= 1, got {self.concept_repeats}")


@dataclass(frozen=True)
class TrainReport:
    """What training did: rows used, samples per concept, the consistency report, seconds."""

    samples: int
    pushes: int
    concept_counts: dict[str, int]
    consistency: ConsistencyReport
    concepts_found: tuple[str, ...]
    concept_seconds: float
    dynamics_seconds: float


@dataclass
class HMAModel:
    """Learned concepts and the concept-conditioned dynamics model."""

    concepts: ConceptSet
    dynamics: BayesianNN
    manifest: dict[str, Any] = field(default_factory=dict)

    def save(self, folder: Path) -> Path:
        """Write the model's three files to ``folder`` (created); returns ``folder``. They are
        written to a staging folder and moved in once all three are whole (a crash or a full disk
        leaves ``folder`` as it was: :func:`~jenga_core.store.files.staged_folder`)."""
        with staged_folder(folder) as staging:
            self.concepts.save(staging / CONCEPTS_FILE)
            self.dynamics.save(staging / DYNAMICS_FILE)
            doc = {"format": "jenga-hma", "version": FORMAT_VERSION, **self.manifest}
            write_text(staging / MANIFEST_FILE, json.dumps(doc, indent=1, default=_json_default))
        return folder

    @classmethod
    def load(cls, folder: Path) -> HMAModel:
        """Read a model written by :meth:`save`; ValueError if it is not one, or is corrupt."""
        if not folder.is_dir():
            raise ValueError(f"{folder} is not an HMA model folder")
        try:
            manifest = json.loads((folder / MANIFEST_FILE).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {folder / MANIFEST_FILE}: {exc}") from exc
        if manifest.get("format") != "jenga-hma":
            raise ValueError(f"{folder} is not an HMA model (manifest format {manifest.get('format')!r})")
        if manifest.get("version") != FORMAT_VERSION:
            raise ValueError(f"HMA model version {manifest.get('version')!r}, this code reads {FORMAT_VERSION}")
        concepts = ConceptSet.load(folder / CONCEPTS_FILE)
        dynamics = BayesianNN.load(folder / DYNAMICS_FILE)
        return cls(concepts, dynamics, manifest)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.integer | np.floating):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON: {type(obj).__name__}")


def train_hma(
    data: TransitionSet,
    config: TrainConfig | None = None,
    on_progress: Callable[[str, float], None] | None = None,
) -> tuple[HMAModel, TrainReport]:
    """Learn concepts from ``data`` (exploration transitions), label it, fit the dynamics.

    ``on_progress(phase, fraction)`` hears "concepts" (0 then 1) and "dynamics" (the fraction
    of ADVI iterations done); an exception it raises stops training."""
    config = config or TrainConfig()
    tell = on_progress or (lambda _phase, _fraction: None)
    if len(data) < MIN_TRAINING_SAMPLES:
        raise ValueError(f"training needs at least {MIN_TRAINING_SAMPLES} exploration samples, got {len(data)}")
    t0 = time.perf_counter()
    tell("concepts", 0.0)
    concepts, consistency = learn_concepts(
        data.features(), data.push, seed=config.seed, repeats=config.concept_repeats, config=config.concepts
    )
    labelled = data.labelled_by(concepts)
    tell("concepts", 1.0)
    t1 = time.perf_counter()
    dynamics = BayesianNN(
        replace(config.dynamics, seed=config.seed), on_iteration=lambda i, n: tell("dynamics", i / max(n, 1))
    )
    dynamics.fit(labelled)
    dynamics.on_iteration = None
    t2 = time.perf_counter()
    counts = np.bincount(labelled.concepts, minlength=len(Concept))
    report = TrainReport(
        samples=len(data),
        pushes=len(data.push_ids()),
        concept_counts={c.label: int(counts[int(c)]) for c in Concept},
        consistency=consistency,
        concepts_found=tuple(sorted(c.label for c in concepts.concepts)),
        concept_seconds=t1 - t0,
        dynamics_seconds=t2 - t1,
    )
    manifest = {"train_config": asdict(config), "report": asdict(report)}
    return HMAModel(concepts, dynamics, manifest), report
