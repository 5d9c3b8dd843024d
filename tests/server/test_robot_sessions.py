"""Robot sessions see and feel: a games job on a robot session plays through the robot driver
(``JENGA_ROBOT_DRIVER``, the emulated rig here) from the state it estimates (the rig camera
segmented and tracked, the filtered force), records what the robot knew, logs its error against
the rig's ground truth, is stamped as a robot run with its driver and perception named, streams
what the robot saw, and hands camera images to the viewers that show them; a sim session's games
see the truth. The rerun log draws and records those images."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from rerun.chunk import RrdReader
from sqlalchemy import func, select

from jenga_core.experiments.observation import PERCEPTION_KEYS
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.robot.calibrate import DriverCalibration
from jenga_core.store import schema as db
from jenga_core.store.store import TrialStore
from server.app import create_app
from server.live.events import BlockBox, CameraEvent, SampleEvent, TowerFrame
from server.live.rerun_entities import CAMERA
from server.live.rerun_log import RerunLog
from server.robot_play import ROBOT_HANDOVER_MARGIN, ROBOT_MOTIONS_PER_SAMPLE, calibration_file, robot_play_fields
from server.settings import Settings

WAIT_S = 240.0
_FX, _QX = STATE_FIELDS.index("f_x"), STATE_FIELDS.index("q_x")


class CameraSpy:
    """A live viewer that shows camera images: keeps each one it is handed (and hears the other
    events of a live viewer, doing nothing with them)."""

    def session_opened(self, session_id: str, boxes: list[BlockBox], finger_radius: float) -> None:
        return None

    def frame(self, session_id: str, frame: TowerFrame) -> None:
        return None

    def session_closed(self, session_id: str) -> None:
        return None

    def run_started(self, run_id: int, kind: str, session_id: str | None) -> None:
        return None

    def sample(self, event: SampleEvent) -> None:
        return None

    def run_ended(self, run_id: int, status: str) -> None:
        return None

    def __init__(self) -> None:
        self.events: list[CameraEvent] = []
        self._lock = threading.Lock()

    def camera(self, event: CameraEvent) -> None:
        with self._lock:
            self.events.append(event)


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, FastAPI, CameraSpy]]:
    settings = Settings(data_dir=tmp_path_factory.mktemp("robot-lab"), viewers=False, camera_every=4)
    app = create_app(settings)
    spy = CameraSpy()
    with TestClient(app) as client:
        app.state.hub.sinks.append(spy)
        yield client, app, spy


def _play(client: TestClient, app: FastAPI, kind: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    r = client.post("/api/v1/sessions", json={"kind": kind, "seed": 1})
    assert r.status_code == 201, r.text
    sid = int(r.json()["id"])
    app.state.sessions.get(sid).ready.result(timeout=WAIT_S)
    body = {"session_id": sid, "model": "shipped", "towers": 1, "seed": 1000, "max_pushes": 2, "expected_max": False}
    started = client.post("/api/v1/jobs/games", json=body)
    assert started.status_code == 202, started.text
    job = app.state.jobs.get(started.json()["id"])
    assert job.ended.wait(WAIT_S), "the games job did not end"
    done: dict[str, Any] = job.view()
    assert done["status"] == "finished", done["error"]
    samples = []
    with client.stream("GET", f"/api/v1/jobs/{done['id']}/events") as stream:
        kind_ = None
        for line in stream.iter_lines():
            if line.startswith("event:"):
                kind_ = line.split(":", 1)[1].strip()
            elif line.startswith("data:") and kind_ == "sample":
                samples.append(json.loads(line.split(":", 1)[1]))
    return done, samples


def _seen_minus_recorded(store: TrialStore, run_id: int, streamed: list[dict[str, Any]]) -> np.ndarray:
    """(n, 2): what the stream showed minus the recorded state (f_x N, q_x m), per sample."""
    truth = store.run_samples(run_id)
    blocks = store.push_blocks(np.unique(truth.push_id))
    by_key = {(blocks[int(p)][:2], int(t)): s for p, t, s in zip(truth.push_id, truth.step, truth.state, strict=True)}
    rows = []
    for event in streamed:
        state = by_key[((event["block"][0], event["block"][1]), event["step"])]
        rows.append((event["force"][0] - state[_FX], event["displacement_mm"] / 1000 - state[_QX]))
    return np.array(rows)


@pytest.fixture(scope="module")
def played(lab: tuple[TestClient, FastAPI, CameraSpy]) -> dict[str, Any]:
    client, app, spy = lab
    robot, robot_samples = _play(client, app, "robot")
    robot_images = list(spy.events)
    sim, sim_samples = _play(client, app, "sim")
    return {
        "robot": robot,
        "robot_samples": robot_samples,
        "robot_images": robot_images,
        "sim": sim,
        "sim_samples": sim_samples,
        "sim_images": spy.events[len(robot_images) :],
    }


def test_a_robot_sessions_games_are_stamped_robot_with_their_perception(
    lab: tuple[TestClient, FastAPI, CameraSpy], played: dict[str, Any]
) -> None:
    client, app, _ = lab
    settings: Settings = app.state.settings
    robot = client.get(f"/api/v1/runs/{played['robot']['run_id']}").json()
    assert robot["kind"] == "game" and robot["session"] == "robot" and robot["status"] == "finished"
    params = robot["params"]
    assert params["driver"] == settings.robot_driver == "emulated" and params["observation"] == "driver"
    assert params["robot_game"]["motions_per_sample"] == ROBOT_MOTIONS_PER_SAMPLE
    assert params["robot_game"]["handover_margin"] == ROBOT_HANDOVER_MARGIN
    assert params["segmenter"] == ("segnet" if settings.perception_weights.is_file() else "classical")
    # the driver's own measured noise (``jenga calibrate``'s file, shipped for the emulated rig)
    calibrated = DriverCalibration.load(calibration_file(settings, "emulated")).observation_std
    assert params["observation_std"] == pytest.approx(list(calibrated))
    sim = client.get(f"/api/v1/runs/{played['sim']['run_id']}").json()
    assert sim["session"] == "sim" and sim["params"]["driver"] is None and sim["params"]["segmenter"] is None
    assert len(played["robot"]["result"]["scores"]) == 1


def test_a_robot_sessions_games_record_their_beliefs_and_perception_error(
    lab: tuple[TestClient, FastAPI, CameraSpy], played: dict[str, Any]
) -> None:
    _, app, _ = lab
    store: TrialStore = app.state.store
    run_id = played["robot"]["run_id"]
    n_samples = store.count_samples(run_id)
    with store.engine.connect() as conn:
        n_beliefs = conn.execute(
            select(func.count()).select_from(db.Belief).where(db.Belief.run_id == run_id)
        ).scalar_one()
    assert n_samples > 0 and n_beliefs == n_samples
    beliefs = [s["belief"] for s in played["robot_samples"] if s["belief"] is not None]
    assert beliefs and all(abs(sum(b.values()) - 1) < 1e-6 for b in beliefs)
    assert set(store.metric_keys(run_id)) >= set(PERCEPTION_KEYS)
    pushes = len({(s["push"]) for s in played["robot_samples"]})
    force_rms = store.metrics(run_id, "perceived_error_rms/f_x")
    assert len(force_rms) == pushes and all(0 < v < 2.0 for _, v in force_rms)
    assert not set(store.metric_keys(played["sim"]["run_id"])) & set(PERCEPTION_KEYS)


def test_the_robot_recorded_what_it_estimated_and_the_sim_the_truth(
    lab: tuple[TestClient, FastAPI, CameraSpy], played: dict[str, Any]
) -> None:
    _, app, _ = lab
    store: TrialStore = app.state.store
    run_id = played["robot"]["run_id"]
    robot = _seen_minus_recorded(store, run_id, played["robot_samples"])
    sim = _seen_minus_recorded(store, played["sim"]["run_id"], played["sim_samples"])
    assert len(robot) > 10 and len(sim) > 10
    np.testing.assert_allclose(sim, 0.0, atol=1e-9)  # a sim session sees and records the truth
    np.testing.assert_allclose(robot, 0.0, atol=1e-9)  # a robot records what it knew: its estimates
    # ...which are not the truth: it felt the force through the sensor's noise and filter and saw
    # the block through the camera (per push, against the rig's ground truth)
    force = [v for _, v in store.metrics(run_id, "perceived_error_rms/f_x")]
    q = [v for _, v in store.metrics(run_id, "perceived_error_rms/q_x")]
    assert force and all(0.005 < v < 2.0 for v in force)
    assert q and all(1e-5 < v < 0.03 for v in q)


def test_a_robot_sessions_camera_images_reach_the_viewers_and_a_sims_do_not(played: dict[str, Any]) -> None:
    images: list[CameraEvent] = played["robot_images"]
    run_id = played["robot"]["run_id"]
    assert images and all(e.run_id == run_id for e in images)
    assert all(e.sample % 4 == 0 for e in images)  # camera_every
    streamed = {(s["push"], s["step"]) for s in played["robot_samples"]}
    assert {(e.push, e.sample) for e in images} <= streamed
    for e in images:
        assert e.patch.shape == (280, 280, 3) and e.patch.dtype == np.uint8
        assert e.labels.shape == (280, 280) and e.labels.max() >= 1
        assert e.tracked.shape == (280, 280) and e.tracked.any()
    assert played["sim_images"] == []


def test_driver_games_take_the_drivers_calibrated_noise_where_it_was_measured(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, viewers=False, robot_calibration_dir=tmp_path / "calibration")
    assert "observation_std" not in robot_play_fields(settings, "emulated")  # none measured: the default
    shipped = DriverCalibration.load(calibration_file(Settings(), "emulated"))
    measured = replace(shipped, observation_std=tuple(2.0 * s for s in shipped.observation_std))
    measured.save(calibration_file(settings, "emulated"))
    assert robot_play_fields(settings, "emulated")["observation_std"] == measured.observation_std
    assert "observation_std" not in robot_play_fields(settings, "another-rig")  # per driver
    assert "observation_std" not in robot_play_fields(_with_observation(settings, "perception"))
    calibration_file(settings, "emulated").write_text("{}")
    with pytest.raises(ValueError, match="not a driver calibration file"):
        robot_play_fields(settings, "emulated")


def _with_observation(settings: Settings, observation: str) -> Settings:
    return settings.model_copy(update={"robot_observation": observation})


def test_the_rerun_log_records_camera_images_on_the_sample_timeline(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    labels = np.zeros((280, 280), np.int32)
    labels[100:140, 60:220] = 1
    with RerunLog(tmp_path, serve=False, linger_s=0.01) as log:
        log.run_started(3, "game", "1")
        for k in range(3):
            patch = rng.integers(0, 255, (280, 280, 3), dtype=np.uint8)
            log.camera(CameraEvent(3, 0, 4 * k, 10 + 4 * k, patch, labels, labels > 0))
        log.camera(CameraEvent(99, 0, 0, 0, patch, labels, labels > 0))  # a run nobody opened: dropped
        log.run_ended(3, "finished")
        assert log.flush(10.0)
        assert log.dropped_images == 0
    rows: dict[int, int] = {}
    for chunk in RrdReader(log.rrd_path(3)).stream().to_chunks():
        if chunk.entity_path != f"/{CAMERA}" or chunk.is_static:
            continue
        columns = chunk.to_record_batch().to_pydict()
        blob = next(k for k in columns if k.startswith("EncodedImage:blob"))
        for sample, push, data in zip(columns["sample"], columns["push"], columns[blob], strict=True):
            assert push == 0
            rows[int(sample)] = len(bytes(data[0]) if isinstance(data, list) else data)
    assert sorted(rows) == [10, 14, 18]
    assert all(1000 < n < 60_000 for n in rows.values())  # JPEG: far under the raw 235 kB
    assert not (tmp_path / "run-99.rrd").exists()
