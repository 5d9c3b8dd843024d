"""Games from the perceived state: ``Games`` with perception builds a camera-and-sensor observer per
game, plays with the measured observation noise, scores on the simulation (the ground truth),
names its perception in the run, logs each push's perception error and hands out camera views."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from jenga_core.experiments import play as play_module
from jenga_core.experiments.observation import (
    PERCEIVED_OBSERVATION_STD,
    PERCEPTION_KEYS,
    CameraView,
    segmenter_factory,
)
from jenga_core.experiments.play import Games, PlayRequest
from jenga_core.experiments.summary import games_summary
from jenga_core.game.play import consecutive_score
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.robot.emulated import EmulatedRig
from jenga_core.robot.interface import Capabilities
from jenga_core.robot.perceived import MeasuredInferenceConfig
from jenga_core.store.schema import RunStatus, SessionKind
from jenga_core.store.store import StoreError, TrialStore

torch.set_num_threads(1)
MODEL = Path(__file__).resolve().parents[3] / "data" / "models" / "hma-default"
_QX = STATE_FIELDS.index("q_x")


def _store(tmp_path: Path) -> TrialStore:
    return TrialStore.open(f"sqlite:///{tmp_path / 'games.db'}")


def test_games_from_perceived_state_play_and_are_scored_on_the_ground_truth(tmp_path: Path) -> None:
    store = _store(tmp_path)
    request = PlayRequest(model_dir=MODEL, towers=1, max_pushes=2, expected_max=False, perception=True)
    views: list[CameraView] = []
    games = Games(store, request, camera=views.append, camera_every=3)
    run_id = games.open(session=SessionKind.ROBOT)
    [(game, expected)] = games.run()
    assert expected is None and len(game.pushes) == 2

    info = store.get_run(run_id)
    assert info.status == RunStatus.FINISHED and info.session == SessionKind.ROBOT
    assert info.params["perception"] is True and info.params["segmenter"] == "classical"
    assert info.params["observation_std"] == pytest.approx(list(PERCEIVED_OBSERVATION_STD))

    # scored on the simulation: its own extractions, as recorded, not what the robot believed
    assert game.score == consecutive_score(game.extractions)
    [tower] = store.tower_outcomes(run_id)
    assert [e.end for e in tower.extractions] == [e.end for e in game.extractions]
    assert games_summary([(game, expected)])["scores"] == [float(game.score)]
    recorded = store.run_samples(run_id)
    truth = np.vstack([p.states() for p in game.pushes if p.samples])
    np.testing.assert_array_equal(recorded.state, truth)  # the store keeps the true states

    # the robot's estimates erred: each push's perception error is logged, none of it zero
    for key in PERCEPTION_KEYS:
        values = store.metrics(run_id, key)
        assert [step for step, _ in values] == [0, 1]
        assert all(np.isfinite(v) and v > 0 for _, v in values), key
    assert max(v for _, v in store.metrics(run_id, "perceived_error_rms/q_x")) < 0.05

    assert views and all(v.run_id == run_id and v.step % 3 == 0 for v in views)
    first = views[0]
    assert first.patch.shape == (280, 280, 3) and first.labels.max() >= 1 and first.tracked.any()


def test_the_perceived_games_infer_with_the_measured_observation_noise() -> None:
    request = PlayRequest(
        model_dir=MODEL, perception=True, observation_std=tuple(0.5 * s for s in PERCEIVED_OBSERVATION_STD)
    )
    config = request.inference_config()
    assert isinstance(config, MeasuredInferenceConfig)
    np.testing.assert_allclose(
        config.observation_std(), np.maximum(0.5 * np.array(PERCEIVED_OBSERVATION_STD), config.min_std)
    )
    assert PlayRequest(model_dir=MODEL).inference_config() is None
    assert PlayRequest(model_dir=MODEL).params()["perception"] is False


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"noise": True, "perception": True}, "exclude each other"),
        ({"perception": True, "driver": "emulated"}, "exclude each other"),
        ({"driver": " "}, "must name a robot driver"),
        ({"driver": "emulated", "segmenter": "segnet"}, "segmenter_weights"),
        ({"perception": True, "segmenter": "segnet"}, "segmenter_weights"),
        ({"perception": True, "segmenter": "sobel"}, "segmenter must be"),
        ({"perception": True, "observation_std": (0.1, 0.2)}, "std needs 9"),
        ({"perception": True, "observation_std": (0.0,) * 9}, "finite and > 0"),
    ],
)
def test_a_bad_perception_request_says_what_is_wrong(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PlayRequest(model_dir=MODEL, **changes)  # type: ignore[arg-type]  # deliberately bad values


def test_a_segnet_file_that_does_not_load_refuses_the_games_without_a_run(tmp_path: Path) -> None:
    store = _store(tmp_path)
    bad = tmp_path / "segnet.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(ValueError, match=r"segnet\.npz"):
        segmenter_factory("segnet", bad)
    request = PlayRequest(model_dir=MODEL, perception=True, segmenter="segnet", segmenter_weights=bad)
    with pytest.raises(StoreError, match="segnet segmenter"):
        Games(store, request).open(session=SessionKind.ROBOT)
    assert store.list_runs(limit=10) == []
    assert segmenter_factory("exact")() is None


def test_games_through_an_unknown_driver_are_refused_without_a_run(tmp_path: Path) -> None:
    store = _store(tmp_path)
    with pytest.raises(StoreError, match="no-such-rig"):
        Games(store, PlayRequest(model_dir=MODEL, driver="no-such-rig")).open(session=SessionKind.ROBOT)
    assert store.list_runs(limit=10) == []
    request = PlayRequest(model_dir=MODEL, driver="emulated", segmenter="exact")
    assert request.observation == "driver" and request.params()["driver"] == "emulated"
    assert isinstance(request.inference_config(), MeasuredInferenceConfig)  # the measured noise, as perception


class _FixedTowerRig(EmulatedRig):
    """The emulated rig as a real rig is: it cannot be reset to a tower of a chosen seed."""

    @property
    def capabilities(self) -> Capabilities:
        return replace(super().capabilities, resettable=False)


@pytest.mark.parametrize(("driver", "has_ceiling"), [(EmulatedRig, True), (_FixedTowerRig, False)])
def test_only_a_tower_built_from_its_seed_has_an_expected_maximum(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, driver: type[EmulatedRig], has_ceiling: bool
) -> None:
    monkeypatch.setattr(play_module, "load_driver", lambda name: driver)
    request = PlayRequest(model_dir=MODEL, towers=1, max_pushes=1, driver="emulated", segmenter="exact")
    games = Games(_store(tmp_path), request)
    games.open(session=SessionKind.ROBOT)
    [(game, expected)] = games.run()
    assert len(game.pushes) == 1
    if has_ceiling:  # the emulator's tower of that seed: a simulated probe of the seed knows it
        assert isinstance(expected, int) and expected > 0
    else:  # a tower the lab did not build: its movable blocks are unknown, not guessed from a sim
        assert expected is None
        assert games_summary([(game, expected)])["expected_max_mean"] is None
