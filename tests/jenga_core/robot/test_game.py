"""Games through a robot driver: the emulated rig found by name, playing from estimated state, its
force limit (the sensor filter's lag undone), its motion noise, its emergency stop, and drivers that
lack ground truth or a gripper."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import dataclass, replace
from importlib.metadata import EntryPoint
from pathlib import Path

import numpy as np
import pytest

from jenga_core.experiments.monitor import RunCancelled
from jenga_core.game.play import GameRecord, NoGameListener, PlayConfig, PolicyController, table1_counts
from jenga_core.game.termination import Termination, check
from jenga_core.perception.segnet import SegNetSegmenter, load_segnet
from jenga_core.primitives.push import ConstantPush, PushConfig, PushObservation
from jenga_core.primitives.records import STATE_DIM, STATE_FIELDS, ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.robot import game as robot_game
from jenga_core.robot.emulated import EmulatedRig, EmulatedRigConfig
from jenga_core.robot.force_filter import LagCompensated
from jenga_core.robot.game import RobotGameEnd, RobotGameRecord, play_robot_game, termination_for
from jenga_core.robot.game_config import RobotGameConfig
from jenga_core.robot.interface import (
    Calibrated,
    Capabilities,
    EmergencyStop,
    Feature,
    FilteredForceSensor,
    GroundTruthSource,
    Manipulator,
    Motion,
    RigCalibration,
    Robot,
    RobotError,
    RobotObservation,
)
from jenga_core.robot.player import RobotPlayer
from jenga_core.robot.registry import ENTRY_POINT_GROUP, available_drivers, load_driver
from jenga_core.robot.tower_watch import TruthWatch
from jenga_core.robot.transfer import outside
from jenga_core.sim.blocks import BlockId, Position, TowerSpec
from jenga_core.sim.settle import SettleConfig
from tests.conftest import SettledTower

QX, QY, FX, FY, P = (STATE_FIELDS.index(n) for n in ("q_x", "q_y", "f_x", "f_y", "p"))
SEGNET = Path(__file__).resolve().parents[3] / "data" / "perception" / "segnet.npz"
SHORT = PushConfig(max_travel=0.012)
"""Pushes of twelve samples: long enough to feel a stuck block, short enough for quick games."""


def _emulated_driver() -> type:
    """The emulated rig's class, by name from the registry (the installed entry point, or the lab's
    own registration when the package is not installed)."""
    if "emulated" in available_drivers():
        return load_driver("emulated")
    return load_driver("emulated", [EntryPoint("emulated", "jenga_core.robot.emulated:EmulatedRig", ENTRY_POINT_GROUP)])


class _Heard(NoGameListener):
    def __init__(self) -> None:
        self.started: list[TowerSpec] = []
        self.pushes: list[PushRecord] = []
        self.extractions: list[ExtractionRecord] = []
        self.ended: list[GameRecord] = []

    def game_started(self, spec: TowerSpec) -> None:
        self.started.append(spec)

    def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
        self.pushes.append(record)

    def extracted(self, record: ExtractionRecord) -> None:
        self.extractions.append(record)

    def game_ended(self, record: GameRecord) -> None:
        self.ended.append(record)


@dataclass
class _Played:
    game: RobotGameRecord
    heard: _Heard
    perturbation: float
    """The true tower perturbation after the game, metres."""


@pytest.fixture(scope="module")
def played() -> Iterator[_Played]:
    """A two-push game of the registered emulated rig with a constant push on tower 0: its first
    block comes out and is placed on top, its second is stuck."""
    driver = _emulated_driver()
    rig = driver(EmulatedRigConfig(seed=0))
    assert all(isinstance(rig, kind) for kind in (Robot, Calibrated, Manipulator, GroundTruthSource))
    assert isinstance(rig, EmulatedRig)
    rig.connect()
    try:
        heard = _Heard()
        start = rig.truth(segmentation=False)
        game = play_robot_game(rig, PolicyController(ConstantPush()), PlayConfig(max_pushes=2), heard, tower_seed=0)
        watch = TruthWatch(rig.sim.spec, start)
        for extraction in game.extractions:
            watch.placed(BlockId(extraction.layer, Position(extraction.position)), rig.truth(segmentation=False))
        yield _Played(game, heard, watch.perturbation(rig.truth(segmentation=False)))
    finally:
        rig.disconnect()


def test_a_game_through_the_registered_driver_has_well_formed_records(played: _Played) -> None:
    game, heard = played.game, played.heard
    assert isinstance(game, GameRecord) and game.end == RobotGameEnd.TERMINATED
    assert game.termination == Termination.PUSH_BUDGET and len(game.pushes) == 2
    assert heard.pushes == list(game.pushes) and heard.ended == [game] and len(heard.started) == 1
    assert heard.extractions == list(game.extractions)
    assert game.ground_truth and len(game.truths) == len(game.estimates) == len(game.belief_traces) == 2
    extracted = [p for p in game.pushes if p.end == PushEnd.EXTRACTABLE]
    assert extracted and len(game.extractions) == len(extracted), "a block came out and the gripper took it"
    assert all(e.end == ExtractionEnd.PLACED for e in game.extractions) and game.score == len(game.extractions)
    for push, est, truth in zip(game.pushes, game.estimates, game.truths, strict=True):
        n = len(push.samples)
        assert n > 0 and est.shape == (n + 1, STATE_DIM) and truth is not None
        assert truth.states.shape == (n + 1, STATE_DIM) and truth.block_poses.shape == (n + 1, 4)
        np.testing.assert_array_equal(push.states(), est[:-1])
        np.testing.assert_array_equal(push.next_states(), est[1:])
        assert [s.step for s in push.samples] == list(range(n))
        assert all(b.time > a.time for a, b in zip(push.samples, push.samples[1:], strict=False))
        assert push.displacement == est[-1, QX]
    counts = table1_counts([game])
    assert counts.all.push_tries == 2 and counts.all.extract_tries == len(game.extractions)
    assert game.sim_time > sum(t.seconds for t in game.transfers) > 0


def test_a_handover_margin_pushes_the_fingertip_past_the_trigger_by_it(played: _Played, rig: EmulatedRig) -> None:
    plain = played.game.pushes[0]
    assert plain.end == PushEnd.EXTRACTABLE
    options = RobotGameConfig(handover_margin=0.003)
    game = play_robot_game(
        rig, PolicyController(ConstantPush()), PlayConfig(max_pushes=1), tower_seed=0, options=options
    )
    [push] = game.pushes
    assert push.end == PushEnd.EXTRACTABLE and game.extractions[0].end == ExtractionEnd.PLACED
    # the fingertip's travel binds now: the push runs until it is 3 mm further past the standoff
    assert len(push.samples) >= len(plain.samples) + 1
    standoff, trigger = PushConfig().standoff, PlayConfig().extract.trigger_displacement
    assert len(push.samples) * PushConfig().step_length - standoff >= trigger + 0.003 - 1e-9
    with pytest.raises(ValueError, match="handover_margin"):
        RobotGameConfig(handover_margin=-0.001)


def test_the_estimates_differ_from_the_truth_by_millimetres(played: _Played) -> None:
    errors = played.game.errors()
    assert errors.shape[1] == STATE_DIM and len(errors) == sum(len(p.samples) + 1 for p in played.game.pushes)
    planar = np.hypot(errors[:, QX], errors[:, QY])
    assert np.abs(errors[:, QX]).max() > 0 and np.abs(errors[:, FX]).max() > 0, "estimates, not the truth"
    # measured: median 0.7 mm, largest 6 mm (the tracker jumps three cells ahead for a few samples)
    assert np.median(planar) < 1.5e-3
    assert np.percentile(planar, 90) < 3.5e-3
    assert planar.max() < 8e-3
    assert np.median(np.abs(errors[:, FX])) < 0.2  # newtons: the filtered force against the instantaneous
    assert 0 < np.abs(errors[:, P]).max() < 1e-3, "p from the camera, within a millimetre of the truth"


def test_the_truth_record_holds_the_true_poses_apart(played: _Played) -> None:
    game = played.game
    scored = game.truth_record()
    assert type(scored) is GameRecord and scored.score == game.score
    for push, truth, mine in zip(scored.pushes, game.truths, game.pushes, strict=True):
        assert truth is not None
        np.testing.assert_array_equal(np.array([s.block_pose for s in push.samples]), truth.block_poses[1:])
        np.testing.assert_array_equal(push.states(), mine.states())
        assert not np.array_equal(push.samples[-1].block_pose, mine.samples[-1].block_pose), "the robot saw an estimate"


def test_the_force_limit_retracts_a_stuck_block(played: _Played, settled_tower: SettledTower) -> None:
    # the game's tower is the session tower (seed 0, settled alike): its loads tell the stuck blocks
    stuck = settled_tower.stuck_blocks(range(settled_tower.sim.spec.layers), min_load=1.0)
    (index,) = [k for k, p in enumerate(played.game.pushes) if p.end == PushEnd.FORCE_LIMIT]
    record, truth = played.game.pushes[index], played.game.truths[index]
    assert BlockId(record.layer, Position(record.position)) in stuck
    assert 0 < len(record.samples) < 20
    last = record.samples[-1]
    limit = PushConfig().force_limit
    assert record.max_force > limit, "tripped on the force estimate"
    assert np.hypot(last.next_state[FX], last.next_state[FY]) < limit, "which the filtered reading lags"
    assert truth is not None and truth.states[-1, QX] < 0.004, "the block hardly moved"
    assert np.hypot(truth.forces[-1, 0], truth.forces[-1, 1]) < 1.6, "stopped near the limit, not at 2 to 3 N"
    assert played.perturbation < 5e-4, "the tower stands undisturbed"


def _filtered(x: np.ndarray, t: np.ndarray, cutoff: float) -> np.ndarray:
    """``x`` (n, 3) through the emulated sensor's first-order filter (NoisySensors' update)."""
    tau = 1.0 / (2.0 * np.pi * cutoff)
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        alpha = (t[k] - t[k - 1]) / (t[k] - t[k - 1] + tau)
        y[k] = y[k - 1] + alpha * (x[k] - y[k - 1])
    return y


def test_lag_compensation_recovers_the_force_the_filter_lags() -> None:
    t = np.arange(200) * 0.002
    ramp = np.outer(np.clip(t - 0.1, 0.0, None) * 60.0, [1.0, -0.5, 0.0])  # a stuck block: 60 N/s from 0.1 s
    ramp[150:] = ramp[149]  # then held
    y = _filtered(ramp, t, 5.0)
    comp = LagCompensated(5.0)
    est = np.array([comp.start(y[0], t[0])] + [comp.update(y[k], t[k]) for k in range(1, len(t))])
    np.testing.assert_allclose(est, ramp, atol=1e-9, err_msg="the filter's equation, solved for its input")
    assert np.abs(y - ramp).max() > 1.0, "the reading itself lags the ramp by a newton and more"
    rng = np.random.default_rng(0)
    noisy = _filtered(ramp + rng.normal(0.0, 0.05, ramp.shape), t, 5.0)
    comp = LagCompensated(5.0)
    est = np.array([comp.start(noisy[0], t[0])] + [comp.update(noisy[k], t[k]) for k in range(1, len(t))])
    assert 0.03 < np.std(est[1:] - ramp[1:]) < 0.07, "about the sensor's own white noise again"
    again = comp.update(noisy[-1] + 5.0, t[-1])
    np.testing.assert_array_equal(again, est[-1], err_msg="a reading no later than the last changes nothing")
    plain = LagCompensated(0.0)
    np.testing.assert_array_equal(plain.update(np.array([1.0, 2.0, 3.0]), 0.0), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(plain.update(np.array([4.0, 5.0, 6.0]), 0.002), [4.0, 5.0, 6.0])
    with pytest.raises(ValueError, match="cut-off"):
        LagCompensated(-1.0)
    with pytest.raises(ValueError, match="force_filter_cutoff"):
        RobotGameConfig(force_filter_cutoff=float("nan"))
    with pytest.raises(ValueError, match="perturbation_source"):
        RobotGameConfig(perturbation_source="oracle")  # type: ignore[arg-type]  # the wrong value on purpose


def test_the_emulated_rig_names_its_force_filter() -> None:
    rig = EmulatedRig(EmulatedRigConfig(noise=replace(EmulatedRigConfig().noise, force_cutoff=12.0)))
    assert isinstance(rig, FilteredForceSensor) and rig.force_filter_cutoff() == 12.0
    assert EmulatedRig().force_filter_cutoff() == EmulatedRigConfig().noise.force_cutoff > 0


def test_the_force_limit_undoes_the_sensor_filters_lag(rig: EmulatedRig, settled_tower: SettledTower) -> None:
    stuck = BlockId(0, Position.MIDDLE)  # the bottom middle block of the rig's tower (seed 0, the session tower)
    assert stuck in settled_tower.stuck_blocks(range(1), min_load=1.0)
    stopped_at = {}
    for cutoff in (None, 0.0):  # the rig's own 5 Hz filter undone, or the filtered reading taken as it is
        rig.reset()
        options = RobotGameConfig(motions_per_sample=6, force_filter_cutoff=cutoff)
        player = RobotPlayer(rig, PlayConfig(push=SHORT), options)
        assert player.force_filter_cutoff == (rig.force_filter_cutoff() if cutoff is None else 0.0)
        pushed = player.push(stuck, ConstantPush())
        assert pushed.record.end == PushEnd.FORCE_LIMIT and pushed.truth is not None
        assert pushed.record.max_force > PushConfig().force_limit
        stopped_at[cutoff] = float(np.hypot(pushed.truth.forces[-1, 0], pushed.truth.forces[-1, 1]))
    # measured: 1.3 N against 2.5 N (the stuck blocks break free at 2.4 to 3.9 N)
    assert stopped_at[None] < 1.6
    assert stopped_at[0.0] > 1.9


def _path(rig: EmulatedRig, targets: np.ndarray) -> np.ndarray:
    out = []
    for target in targets:
        rig.send(Motion(target, 0.02))
        out.append(rig.truth(segmentation=False).finger_position)
    return np.array(out)


def test_motion_noise_moves_the_executed_path_and_is_off_at_zero() -> None:
    def build(sd: float) -> EmulatedRig:
        rig = EmulatedRig(EmulatedRigConfig(seed=0, settle_time=0.0, motion_sd=sd, motion_correlation_time=0.0))
        rig.connect()
        return rig

    exact, noisy = build(0.0), build(1e-3)
    try:
        park = exact.truth(segmentation=False).finger_position
        targets = park + np.outer(np.linspace(0.0, 0.04, 40), [1.0, 0.5, 0.0])
        exact_path, noisy_path = _path(exact, targets), _path(noisy, targets)
        assert np.abs(exact_path - targets).max() < 5e-5, "without motion noise it goes where it is told"
        offsets = noisy_path - targets
        assert np.linalg.norm(offsets, axis=1).min() > 1e-5
        assert 0.6e-3 < offsets.std() < 1.4e-3, "the executed offsets have the configured spread"
        assert np.abs(offsets.mean(axis=0)).max() < 0.6e-3
        reported = noisy.observe(image=False).finger_position
        truth = noisy.truth(segmentation=False).finger_position
        assert np.linalg.norm(reported - truth) < 6 * noisy.config.noise.finger_sd, "reports where it is"
        assert np.linalg.norm(truth - targets[-1]) > 1e-4, "...not where it was told"
        noisy.reset()
        np.testing.assert_allclose(_path(noisy, targets), noisy_path, atol=1e-9, err_msg="seeded: the same again")
    finally:
        exact.disconnect()
        noisy.disconnect()
    with pytest.raises(ValueError, match="motion_sd"):
        EmulatedRigConfig(motion_sd=-1.0)


def test_an_emergency_stop_from_another_thread_ends_the_game_cleanly(rig: EmulatedRig) -> None:
    pushing = threading.Event()

    def stop_once_pushing() -> None:
        pushing.wait(60)
        rig.stop()

    stopper = threading.Thread(target=stop_once_pushing)
    stopper.start()

    def tap(obs: PushObservation, action: np.ndarray) -> None:
        if obs.step == 2:
            pushing.set()

    heard = _Heard()
    try:
        game = play_robot_game(
            rig, PolicyController(ConstantPush()), PlayConfig(push=SHORT), heard, tower_seed=0, tap=tap
        )
    finally:
        pushing.set()
        stopper.join()
    assert game.end == RobotGameEnd.EMERGENCY_STOP and "emergency-stopped" in game.reason
    assert game.termination == termination_for(RobotGameEnd.EMERGENCY_STOP) == Termination.EMERGENCY_STOP
    assert heard.ended == [game] and heard.pushes == list(game.pushes)
    assert len(game.pushes) == len(game.truths) == len(game.estimates) == len(game.belief_traces)
    assert all(p.end != PushEnd.NO_ACCESS for p in game.pushes) and len(game.pushes) < 3
    if game.interrupted is not None:  # stopped during a push: its samples so far, apart
        assert game.interrupted not in game.pushes and len(game.interrupted.samples) >= 2
    with pytest.raises(EmergencyStop):
        rig.observe()


def test_a_stop_between_pushes_leaves_no_interrupted_push(rig: EmulatedRig) -> None:
    class StopAfterFirst(_Heard):
        def pushed(self, record: PushRecord, beliefs: np.ndarray | None) -> None:
            super().pushed(record, beliefs)
            stopping = threading.Thread(target=rig.stop)
            stopping.start()
            stopping.join()

    heard = StopAfterFirst()
    game = play_robot_game(rig, PolicyController(ConstantPush()), PlayConfig(push=SHORT), heard, tower_seed=0)
    assert game.end == RobotGameEnd.EMERGENCY_STOP and game.interrupted is None
    assert len(game.pushes) == 1 and heard.ended == [game]


@pytest.mark.parametrize("park", [True, False])
def test_a_cancel_in_the_middle_of_a_push_backs_the_fingertip_out_before_it_goes_on(
    rig: EmulatedRig, park: bool
) -> None:
    inside: list[np.ndarray] = []

    def tap(obs: PushObservation, action: np.ndarray) -> None:
        if obs.step == 3:
            inside.append(rig.observe(image=False).finger_position.copy())
            raise RunCancelled("cancelled on request")

    options = RobotGameConfig(park=park)
    player = RobotPlayer(rig, PlayConfig(push=SHORT), options)  # only for the keep-out radius
    with pytest.raises(RunCancelled):
        play_robot_game(
            rig, PolicyController(ConstantPush()), PlayConfig(push=SHORT), tower_seed=0, options=options, tap=tap
        )
    assert inside and not outside(inside[0], player.radius)  # the cancel came with the fingertip in the tower
    here = rig.observe(image=False).finger_position
    assert outside(here, player.radius - 2e-3)  # backed out of it (the rig's pose noise aside)
    park_pose = rig.calibration().park
    assert (float(np.linalg.norm(here - park_pose)) < 5e-3) == park


class _BareRig:
    """A driver with neither ground truth nor a gripper: the emulated rig seen only through the
    Robot and Calibrated members (as a real rig without a gripper would be)."""

    def __init__(self, rig: EmulatedRig) -> None:
        self.rig = rig

    @classmethod
    def observation_features(cls) -> tuple[Feature, ...]:
        return EmulatedRig.observation_features()

    @classmethod
    def action_features(cls) -> tuple[Feature, ...]:
        return EmulatedRig.action_features()

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(resettable=False, ground_truth=False, real_time=False)

    @property
    def is_connected(self) -> bool:
        return self.rig.is_connected

    def connect(self) -> None:
        self.rig.connect()

    def disconnect(self) -> None:
        self.rig.disconnect()

    def observe(self, *, image: bool = True) -> RobotObservation:
        return self.rig.observe(image=image)

    def send(self, motion: Motion) -> None:
        self.rig.send(motion)

    def stop(self) -> None:
        self.rig.stop()

    def reset(self, seed: int | None = None) -> None:
        raise NotImplementedError

    def calibration(self) -> RigCalibration:
        return self.rig.calibration()


def test_a_driver_without_truth_or_gripper_plays_from_the_camera_and_stops_at_an_extractable_block(
    rig: EmulatedRig,
) -> None:
    bare = _BareRig(rig)
    net, _ = load_segnet(SEGNET)
    assert isinstance(bare, Robot) and not isinstance(bare, Manipulator) and not isinstance(bare, GroundTruthSource)
    with pytest.raises(RobotError, match="give one"):
        RobotPlayer(bare)
    with pytest.raises(RobotError, match="no ground truth to take the perturbation from"):
        RobotPlayer(bare, options=RobotGameConfig(perturbation_source="truth"), segmenter=SegNetSegmenter(net))
    play = PlayConfig(push=SHORT, max_pushes=4, extract=replace(PlayConfig().extract, trigger_displacement=0.006))
    game = play_robot_game(bare, PolicyController(ConstantPush()), play, tower_seed=0, segmenter=SegNetSegmenter(net))
    assert not game.ground_truth and all(t is None for t in game.truths)
    assert game.end == RobotGameEnd.NO_MANIPULATOR and "has no gripper" in game.reason
    assert game.pushes[-1].end == PushEnd.EXTRACTABLE and game.extractions == ()
    p = np.concatenate([e[:, P] for e in game.estimates])
    assert np.all(np.isfinite(p)) and np.all(p >= 0) and np.any(p > 0), "p is estimated from the camera"
    assert p.max() < 0.002, "a few short pushes hardly perturb the tower"
    assert game.errors().shape == (0, STATE_DIM)
    with pytest.raises(ValueError, match="no ground truth"):
        game.truth_record()


def test_the_truth_watch_is_the_simulations_termination_check(rig: EmulatedRig) -> None:
    sim = rig.sim
    watch = TruthWatch(sim.spec, rig.truth(segmentation=False))
    block = BlockId(4, Position.LEFT)
    pose = sim.block_pose(block)
    sim.teleport_block(block, pose.position + np.array([0.0, -0.09, -0.03]), pose.quaternion)
    top = BlockId(sim.spec.layers - 1, Position.MIDDLE)
    turn = np.array([np.cos(0.1), np.sin(0.1), 0.0, 0.0])
    sim.teleport_block(top, sim.block_pose(top).position, turn)
    truth = rig.truth(segmentation=False)
    # the simulation's reference is the settled tower one physics step earlier: a nanometre apart
    np.testing.assert_allclose(watch.displacements(truth), sim.block_displacements(), atol=1e-6)
    assert watch.tilt(truth) == pytest.approx(sim.tower_tilt(), abs=1e-6)
    assert watch.perturbation(truth, exclude=block) == pytest.approx(sim.tower_perturbation(exclude=block), abs=1e-6)
    config = PlayConfig().termination
    assert watch.check(truth) == check(sim, config) == Termination.BLOCK_DROPPED


def test_the_robot_waits_for_the_tower_to_settle_and_the_game_waits_after_every_primitive(
    rig: EmulatedRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    player = RobotPlayer(rig, PlayConfig(), RobotGameConfig(), segmenter=None)
    sim = rig.sim
    block = BlockId(sim.spec.layers - 1, Position.MIDDLE)
    pose = sim.block_pose(block)
    sim.teleport_block(block, pose.position + np.array([0.0, 0.0, 0.004]), pose.quaternion)
    config = SettleConfig(max_speed=0.002, min_time=0.05, max_time=1.0)
    t0 = sim.time
    player.settle(config)
    assert config.min_time <= sim.time - t0 < config.max_time, "it waited until the tower was still"
    assert float(sim.block_speeds().max()) < 2 * config.max_speed
    np.testing.assert_allclose(sim.finger_position(), player.here, atol=0.002)  # it held outside the tower

    waited: list[float] = []

    class Timed(RobotPlayer):
        def settle(self, settle: SettleConfig) -> None:
            t = rig.sim.time
            super().settle(settle)
            waited.append(rig.sim.time - t)

    monkeypatch.setattr(robot_game, "RobotPlayer", Timed)
    game = play_robot_game(rig, PolicyController(ConstantPush()), PlayConfig(max_pushes=2), tower_seed=0)
    assert len(waited) == len(game.pushes) + len(game.extractions) and all(w > 0 for w in waited)
