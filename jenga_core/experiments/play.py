"""A game series: the HMA controller plays unseen towers, recorded with its beliefs."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy import stats

from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAConfig, HMAController
from jenga_core.experiments.monitor import Monitor, PushCounter, QuietMonitor, StepInfo, check_stop, run_in_order
from jenga_core.game.exploration import tower_seeds
from jenga_core.game.movability import ProbeConfig, probe_tower
from jenga_core.game.play import GameRecord, PlayConfig, play_game, table1_counts
from jenga_core.inference.exact import ExactInference, FilteredInference
from jenga_core.models.hma import HMAModel
from jenga_core.primitives.push import PushObservation
from jenga_core.primitives.records import PushRecord
from jenga_core.store.recording import GameRecorder
from jenga_core.store.schema import RunKind, SessionKind
from jenga_core.store.store import StoreError, TrialStore

PLAY_SEED = 1000
"""Default seed of the test towers: apart from exploration's seeds (0, 1, ...)."""

Engine = Literal["window", "hmm"]


@dataclass(frozen=True)
class PlayRequest:
    """Play ``towers`` new towers from ``seed`` with the model in ``model_dir``.

    ``noise``: the controller sees states through observation noise (a robot session);
    ``inference``: the window engine or the HMM filter; ``expected_max``: probe each tower for
    its movable playable blocks first (the score's ceiling); ``workers``: games side by side.
    """

    model_dir: Path
    towers: int = 1
    seed: int = PLAY_SEED
    max_pushes: int | None = None
    noise: bool = False
    inference: Engine = "window"
    expected_max: bool = True
    workers: int = 1
    model_run: int | None = None
    controller: HMAConfig = field(default_factory=HMAConfig)

    def __post_init__(self) -> None:
        if not 1 <= self.towers <= 1000:
            raise ValueError(f"towers must be 1 to 1000, got {self.towers}")
        if not 0 <= self.seed <= 2**32 - 1:
            raise ValueError(f"seed must be 0 to {2**32 - 1}, got {self.seed}")
        if self.max_pushes is not None and self.max_pushes < 1:
            raise ValueError(f"max_pushes must be at least 1, got {self.max_pushes}")
        if self.inference not in ("window", "hmm"):
            raise ValueError(f"inference must be 'window' or 'hmm', got {self.inference!r}")

    @property
    def config(self) -> PlayConfig:
        return PlayConfig(max_pushes=self.max_pushes)

    def params(self) -> dict[str, Any]:
        return {
            "command": "play",
            "model": str(self.model_dir),
            "model_run": self.model_run,
            "towers": self.towers,
            "tower_seeds": tower_seeds(self.seed, self.towers),
            "observation_noise": self.noise,
            "config": asdict(self.config),
            "controller": asdict(self.controller),
            "inference": self.inference,
        }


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
    model: HMAModel, seed: int, noise: bool, config: HMAConfig, engine: Engine = "window"
) -> HMAController:
    """An HMA controller of one game over a loaded model (its BNN is read-only: games share
    it); the observation-noise and MPC streams are drawn independently from ``seed``."""
    inference = ExactInference(model.dynamics) if engine == "window" else FilteredInference(model.dynamics)
    noise_seed, mpc_seed = np.random.SeedSequence(seed).spawn(2)
    rng = np.random.default_rng(noise_seed) if noise else None
    cfg = replace(config, mpc=replace(config.mpc, seed=int(mpc_seed.generate_state(1)[0])))
    return HMAController(model.dynamics, inference, cfg, noise_rng=rng)


class _Recorder(GameRecorder):
    def __init__(
        self, store: TrialStore, run_id: int, names: tuple[str, ...], monitor: Monitor, counter: PushCounter
    ) -> None:
        super().__init__(store, run_id, names)
        self.monitor = monitor
        self.counter = counter

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
        super().pushed(record, beliefs)
        self.counter.add()
        check_stop(self.monitor)


class Games:
    """Load the model and open the run with :meth:`open` (a bad model records nothing), then
    :meth:`run`; returns each game with its expected maximum."""

    kind = RunKind.GAME
    unit = "game"

    def __init__(self, store: TrialStore, request: PlayRequest) -> None:
        self.store = store
        self.request = request
        self.run_id: int | None = None
        self.model: HMAModel | None = None

    def open(self, code_version: str = "unknown", session: SessionKind = SessionKind.SIM) -> int:
        try:
            self.model = HMAModel.load(self.request.model_dir)
        except (OSError, ValueError, KeyError) as exc:
            raise StoreError(f"cannot load the model in {self.request.model_dir}: {exc}") from exc
        self.run_id = self.store.open_run(
            RunKind.GAME, self.request.params(), seed=self.request.seed, code_version=code_version, session=session
        )
        return self.run_id

    def run(self, monitor: Monitor | None = None) -> list[tuple[GameRecord, int | None]]:
        if self.run_id is None or self.model is None:
            raise RuntimeError("open the games before running them")
        mon = monitor or QuietMonitor()
        run_id, model, req = self.run_id, self.model, self.request
        names = tuple(c.label for c in Concept)
        config = req.config
        mon.opened(run_id, req.towers, self.unit)
        counter = PushCounter()

        def one(tower_seed: int) -> tuple[GameRecord, int | None]:
            controller = controller_for(model, tower_seed, req.noise, req.controller, req.inference)
            expected = None
            if req.expected_max:
                stats = probe_tower(tower_seed, ProbeConfig(tower=config.tower, physics=config.physics, drift_time=0.0))
                expected = round(stats.movable_fraction * len(stats.blocks))
            recorder = _Recorder(self.store, run_id, names, mon, counter)

            def tap(obs: PushObservation, action: np.ndarray) -> None:
                check_stop(mon)
                belief = controller.beliefs[-1].probs if controller.beliefs else None
                mon.stepped(StepInfo(counter.value, obs.step, obs.block.index, obs.state, action, belief))

            game = play_game(tower_seed, controller, config, recorder, expected_max=expected, watch=mon.watch, tap=tap)
            return game, expected

        with self.store.closing(run_id):
            check_stop(mon)
            return run_in_order(one, tower_seeds(req.seed, req.towers), req.workers, mon)


def mean_ci95(values: list[float]) -> tuple[float, float, float]:
    """Mean and the 95% interval of the mean (Student t); the interval is NaN under 2 values."""
    n = len(values)
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(np.mean(values))
    if n < 2:
        return mean, float("nan"), float("nan")
    half = float(stats.t.ppf(0.975, n - 1)) * float(np.std(values, ddof=1)) / np.sqrt(n)
    return mean, mean - half, mean + half


def games_summary(results: list[tuple[GameRecord, int | None]]) -> dict[str, Any]:
    """Scores of a game series: each game's score and ceiling, their mean with its 95%
    interval, the fraction of the ceiling reached, terminations and the paper's Table 1."""
    games = [g for g, _ in results]
    scores = [float(g.score) for g in games]
    mean, lo, hi = mean_ci95(scores)
    expected = [e for _, e in results if e is not None]
    return {
        "tower_seeds": [g.tower_seed for g in games],
        "scores": scores,
        "expected_max": [e for _, e in results],
        "score_mean": mean,
        "score_ci95": [lo, hi],
        "expected_max_mean": sum(expected) / len(expected) if expected else None,
        "fraction_of_max": (sum(scores) / sum(expected)) if expected and sum(expected) else None,
        "terminations": [g.termination.value for g in games],
        "table1": asdict(table1_counts(games)),
        "wall_time": sum(g.wall_time for g in games),
    }
