"""Who plays a game series and with what model: the player a model name asks for, the model
folder a name or run id points to (its files checked), and the HMA controller of one game over
a loaded model.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np

from jenga_core.control.hma import HMAConfig, HMAController, StateObserver
from jenga_core.game.oracle import ORACLE
from jenga_core.inference.belief import ConceptInference, InferenceConfig
from jenga_core.inference.exact import ExactInference, FilteredInference
from jenga_core.models.hma import HMAModel
from jenga_core.store.store import StoreError, TrialStore

Engine = Literal["window", "hmm"]
"""The concept inference of a game: the exact window engine or the HMM filter."""
Player = Literal["hma", "oracle", "exploration"]
"""Who plays: the HMA controller, the oracle (perfect knowledge) or the base exploration policy."""


def player_for(model: str) -> Player:
    """The player a model name asks for: ``oracle`` and ``exploration`` need no model; anything
    else (``shipped``, a run id, a folder) is an HMA model."""
    return "oracle" if model == ORACLE else "exploration" if model == "exploration" else "hma"


def model_folder(store: TrialStore, spec: str, shipped: Path) -> tuple[Path, int | None]:
    """The model folder named by ``spec``: "shipped", a training run id (its files checked
    against their recorded SHA-256) or a folder path; and the run id when it is one."""
    if spec == "shipped":
        return shipped, None
    if spec.isdigit():
        return run_model_folder(store, int(spec)), int(spec)
    path = Path(spec)
    if not path.is_dir():
        raise StoreError(f"model {spec!r} is neither a training run id nor a model folder (nor 'shipped')")
    return path, None


def run_model_folder(store: TrialStore, run_id: int) -> Path:
    """The folder of the HMA model run ``run_id`` recorded (a training run, or an evaluation's
    HMA cell), its files checked against their recorded SHA-256."""
    arts = [a for a in store.model_artifacts(run_id) if a.kind.startswith("hma/")]
    if not any(a.kind == "hma/manifest" for a in arts):
        raise StoreError(f"run {run_id} has no HMA model (is it a finished training run?)")
    paths = [store.verify_artifact(a) for a in arts]
    return paths[0].parent


def controller_for(
    model: HMAModel,
    seed: int,
    noise: bool,
    config: HMAConfig,
    engine: Engine = "window",
    *,
    inference: InferenceConfig | None = None,
    observer: StateObserver | None = None,
) -> HMAController:
    """An HMA controller of one game over a loaded model (its BNN is read-only: games share
    it); the observation-noise and MPC streams are drawn independently from ``seed``.
    ``inference``: the inference model (None: the default); ``observer``: what the controller
    sees instead of the true states (then ``noise`` must be False)."""
    if noise and observer is not None:
        raise ValueError("a controller sees either noisy true states or an observer's estimates, not both")
    engine_: ConceptInference
    if engine == "window":
        engine_ = ExactInference(model.dynamics, inference)
    else:
        engine_ = FilteredInference(model.dynamics, inference)
    noise_seed, mpc_seed = np.random.SeedSequence(seed).spawn(2)
    rng = np.random.default_rng(noise_seed) if noise else None
    cfg = replace(config, mpc=replace(config.mpc, seed=int(mpc_seed.generate_state(1)[0])))
    return HMAController(model.dynamics, engine_, cfg, noise_rng=rng, observer=observer)
