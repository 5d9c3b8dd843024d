"""The PPO baseline: the Gymnasium environment over the tower (API, seeding, the supplement's
reward, termination, the same samples as the push primitive), PPO learning a toy push task,
and the trained policy as a push policy and game controller (actions, determinism, files, a game)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from jenga_core.baselines.ppo import PPOConfig, PPOPolicy, ScaledObservation, learn_ppo, train_ppo, training_env
from jenga_core.baselines.ppo_env import (
    JengaPushEnv,
    JengaPushEnvConfig,
    RewardConfig,
    action_bounds,
    grasp_reward,
    sample_reward,
)
from jenga_core.game.play import GameRecord, PlayConfig, play_game
from jenga_core.primitives.push import PushObservation, push
from jenga_core.primitives.records import STATE_FIELDS, PushEnd
from jenga_core.sim.blocks import BlockId, Position, TowerConfig, TowerSpec
from jenga_core.sim.tower import TowerSim

QX = STATE_FIELDS.index("q_x")
P = STATE_FIELDS.index("p")
SMALL = JengaPushEnvConfig(tower=TowerConfig(layers=6))
"""Six layers (nine playable blocks): a tower builds in a fraction of a second."""
STRAIGHT = np.array([0.0, 0.0, -1.0], dtype=np.float32)


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    """PPO's tiny networks run fastest on one thread (several threads on shared cores were 5x slower)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def env() -> JengaPushEnv:
    return JengaPushEnv(SMALL)


def _push_block(env: JengaPushEnv, action: np.ndarray) -> tuple[list[float], dict[str, Any]]:
    """Step ``action`` until the present push ends; the rewards and the last info."""
    rewards = []
    while True:
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        if info["push_end"] is not None or terminated or truncated:
            return rewards, info


# -- the environment ----------------------------------------------------------------------------


def test_passes_gymnasium_check_env(env: JengaPushEnv) -> None:
    check_env(env, skip_render_check=True)


def test_seeded_reset_repeats_the_tower_and_first_observation(env: JengaPushEnv) -> None:
    obs_a, info_a = env.reset(seed=3)
    first = env.sim.block_positions() if env.sim is not None else None
    obs_b, info_b = env.reset(seed=3)
    assert info_a == info_b
    assert np.array_equal(obs_a, obs_b)
    assert first is not None and env.sim is not None and np.array_equal(first, env.sim.block_positions())
    obs_c, info_c = env.reset(seed=4)
    assert info_c["tower_seed"] != info_a["tower_seed"]
    _, info_d = env.reset(seed=9, options={"tower_seed": info_a["tower_seed"]})
    assert info_d["tower_seed"] == info_a["tower_seed"]
    assert obs_a.dtype == np.float32 and obs_a.shape == (9,)
    assert env.observation_space.contains(obs_c)


def test_sample_reward_is_the_supplements_formula_on_hand_made_cases() -> None:
    r = RewardConfig()
    # b1 dx in millimetres: 2 mm earn 0.2; a block going back earns nothing.
    assert sample_reward(0.002, 0.0, r) == pytest.approx(0.2)
    assert sample_reward(-0.001, 0.0, r) == 0.0
    # p in the paper's unit (0.05 m each): 1 mm of mean displacement (0.02) is below the band.
    assert sample_reward(0.001, 0.001, r) == pytest.approx(0.1)
    # 10 mm (0.2) is moderate: - b2 * 0.2.
    assert sample_reward(0.001, 0.010, r) == pytest.approx(0.1 - 0.2 * 0.2)
    # The band is 0.08 < p < 0.4: 3.9 mm (0.078) is under it, 4.1 mm (0.082) and 19 mm (0.38) in it.
    assert sample_reward(0.0, 0.0039, r) == 0.0
    assert sample_reward(0.0, 0.0041, r) == pytest.approx(-0.2 * 0.082)
    assert sample_reward(0.0, 0.019, r) == pytest.approx(-0.2 * 0.38)
    # 21 mm (0.42) is large: - b3 * 100 and no D1.
    assert sample_reward(0.0, 0.021, r) == pytest.approx(-100 * 100)
    # 30 mm (0.6) is large: - b3 * 100, and D1 is zero there.
    assert sample_reward(0.001, 0.030, r) == pytest.approx(0.1 - 100 * 100)
    assert grasp_reward(True, r) == 4.0
    assert grasp_reward(False, r) == 0.0
    other = RewardConfig(gains=(1.0, 2.0, 3.0, 5.0), perturbation_unit=0.01)
    assert sample_reward(0.003, 0.002, other) == pytest.approx(3.0 - 2.0 * 0.2)
    assert sample_reward(0.0, 0.005, other) == pytest.approx(-3.0 * 100)
    assert grasp_reward(True, other) == 5.0


def test_step_rewards_follow_the_formula_and_a_grasp_earns_b4(env: JengaPushEnv) -> None:
    r = SMALL.reward
    for seed in range(8):
        env.reset(seed=seed)
        rewards, info = _push_block(env, STRAIGHT)
        record = env.pushes[-1]
        expected = [
            sample_reward(float(s.next_state[QX] - s.state[QX]), float(s.next_state[P]), r) for s in record.samples
        ]
        if info["extraction"] is None:
            assert rewards == pytest.approx(expected)
            continue
        assert record.end == PushEnd.EXTRACTABLE
        assert info["extraction"] == "placed"
        expected[-1] += r.gains[3]
        assert rewards == pytest.approx(expected)
        assert sum(rewards) > 3.0  # about 34 mm at 0.1 a millimetre, and the grasp
        return
    pytest.fail("no first block of eight towers came out under a straight push")


def test_a_push_gives_the_same_samples_as_the_push_primitive(env: JengaPushEnv) -> None:
    def action(k: int) -> np.ndarray:
        return np.array([0.1 * np.sin(k), 0.003 * np.cos(0.3 * k), 0.0])

    class Scripted:
        def start(self, block: BlockId) -> float:
            return SMALL.start_contact

        def act(self, obs: PushObservation) -> np.ndarray:
            return action(obs.step)

    ends = set()
    for seed in (0, 1):
        env.reset(seed=seed)
        k = 0
        while True:
            *_, info = env.step(action(k))
            k += 1
            if info["push_end"] is not None:
                break
        mine = env.pushes[-1]
        block = BlockId(mine.layer, Position(mine.position))
        assert env.tower_seed is not None
        sim = TowerSim(TowerSpec.sample(env.tower_seed, SMALL.tower), SMALL.physics, SMALL.finger, SMALL.settle_time)
        theirs = push(sim, block, Scripted(), SMALL.push, extract_displacement=SMALL.extract.trigger_displacement)
        assert mine.end == theirs.end
        assert len(mine.samples) == len(theirs.samples) > 0
        for a, b in zip(mine.samples, theirs.samples, strict=True):
            assert np.array_equal(a.state, b.state) and np.array_equal(a.next_state, b.next_state)
            assert np.array_equal(a.action, b.action) and a.time == b.time
        assert mine.perturbation == theirs.perturbation
        ends.add(mine.end)
    assert len(ends) == 2  # one block came out, one was stuck


def test_retract_ends_the_push_without_a_sample_and_moves_on(env: JengaPushEnv) -> None:
    _, info0 = env.reset(seed=2)
    env.step(STRAIGHT)
    _, reward, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.7], dtype=np.float32))
    assert info["push_end"] == "retract" and reward == 0.0
    assert not terminated and not truncated
    assert env.pushes[-1].end == PushEnd.RETRACT and len(env.pushes[-1].samples) == 1
    assert info0["block"] == info["block"]
    _, _, _, _, info_next = env.step(STRAIGHT)
    assert info_next["block"] != info0["block"]


def test_truncated_at_the_step_limit() -> None:
    env = JengaPushEnv(JengaPushEnvConfig(tower=TowerConfig(layers=6), max_steps=3))
    env.reset(seed=0)
    flags = [env.step(STRAIGHT)[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


def test_terminated_with_the_large_penalty_when_the_tower_falls(env: JengaPushEnv) -> None:
    env.reset(seed=1)
    _, reward, terminated, _, _ = env.step(STRAIGHT)
    assert not terminated and reward > -1.0
    sim = env.sim
    assert sim is not None
    top = sim.spec.layers - 1
    for i, pos in enumerate(Position):  # knock the top two layers off onto the table
        for layer in (top, top - 1):
            block = BlockId(layer, pos)
            sim.teleport_block(
                block, np.array([0.3 + 0.1 * i, 0.1 * (top - layer) + 0.2, 0.01]), np.array([1, 0, 0, 0.0])
            )
    _, reward, terminated, truncated, info = env.step(STRAIGHT)
    assert terminated and not truncated
    assert info["termination"] == "tower_toppled"
    assert reward < -100 * 100 + 1  # b3 * D2: the perturbation is far past 0.4
    with pytest.raises(RuntimeError):
        env.step(STRAIGHT)


def test_rejects_non_finite_actions(env: JengaPushEnv) -> None:
    env.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.array([np.nan, 0.0, 0.0], dtype=np.float32))


# -- PPO learns ---------------------------------------------------------------------------------


class ToyPush(gym.Env[np.ndarray, np.ndarray]):
    """A block to push 1 unit a step with the Jenga action's shape ``(phi, w, v)`` in [-1, 1]:
    nothing moves on the first step (the approach), then the block advances ``max(0, 1 - 2|phi|)``
    and earns 0.1 a unit; out at 4 units it earns 4 more and the episode ends; ``v >= 0`` retracts
    and ends it. A random policy retracts within a step or two."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.t, self.d = 0, 0.0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.t, self.d = 0, 0.0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.d / 4.0, self.t / 12.0], dtype=np.float32)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        self.t += 1
        if a[2] >= 0:
            return self._obs(), 0.0, True, False, {}
        dx = max(0.0, 1.0 - 2.0 * abs(a[0])) if self.t > 1 else 0.0
        self.d += dx
        out = self.d >= 4.0
        return self._obs(), 0.1 * dx + (4.0 if out else 0.0), out, self.t >= 12 and not out, {}


def _mean_return(act: Any, episodes: int, seed: int) -> float:
    env, total = ToyPush(), 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        while True:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += reward
            if terminated or truncated:
                break
    return total / episodes


def test_ppo_learns_to_push_the_toy_block_out() -> None:
    rng = np.random.default_rng(0)
    random_return = _mean_return(lambda _: rng.uniform(-1, 1, 3), 200, 0)
    actor, used = learn_ppo(ToyPush, PPOConfig(), samples=3000, seed=0)
    learned = _mean_return(lambda obs: actor.predict(obs, deterministic=True)[0], 20, 100)
    assert used == 3000  # 20 updates of 150 samples
    assert random_return < 0.5
    assert learned > 4.0  # pushes straight, never retracts: 0.1 * 4 + 4 = 4.4 at best


def test_training_is_deterministic_for_a_seed() -> None:
    probes = np.array([[0.0, 0.0], [0.5, 0.3], [0.9, 0.8]], dtype=np.float32)
    a, _ = learn_ppo(ToyPush, PPOConfig(), samples=300, seed=5)
    b, _ = learn_ppo(ToyPush, PPOConfig(), samples=300, seed=5)
    c, _ = learn_ppo(ToyPush, PPOConfig(), samples=300, seed=6)
    act = [m.predict(probes, deterministic=True)[0] for m in (a, b, c)]
    assert np.array_equal(act[0], act[1])
    assert not np.allclose(act[0], act[2])


def test_small_budget_makes_one_update_on_exactly_its_samples() -> None:
    _, used = learn_ppo(ToyPush, PPOConfig(), samples=30, seed=0)
    assert used == 30
    with pytest.raises(ValueError):
        learn_ppo(ToyPush, PPOConfig(), samples=1, seed=0)


# -- the trained policy ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def policy() -> PPOPolicy:
    progress: list[tuple[int, int]] = []
    trained = train_ppo(PPOConfig(env=SMALL), samples=150, seed=1, progress=lambda d, t: progress.append((d, t)))
    assert progress[-1] == (150, 150) and len(progress) == 75  # two environments a step
    return trained


def _states(n: int, seed: int) -> np.ndarray:
    """Plausible states: a block at rest or moving, touched or not, in SI units."""
    rng = np.random.default_rng(seed)
    s = np.zeros((n, 9))
    s[:, QX] = rng.uniform(-0.001, 0.035, n)
    s[:, 2] = rng.uniform(0.007, 0.2, n)
    s[:, 4] = rng.uniform(0.0, 1.2, n)
    s[:, P] = rng.uniform(0.0, 0.003, n)
    s[:, 7] = rng.uniform(-0.045, -0.01, n)
    return s


def test_policy_actions_are_finite_in_the_action_space_and_deterministic(policy: PPOPolicy) -> None:
    low, high = action_bounds(SMALL)
    space = gym.spaces.Box(low, high, dtype=np.float32)
    for s in _states(50, 0):
        a = policy.action(s)
        assert a.shape == (3,) and np.all(np.isfinite(a))
        assert space.contains(a.astype(np.float32))
        assert np.array_equal(a, policy.action(s))
    assert policy.start(BlockId(0, Position.LEFT)) == SMALL.start_contact
    assert policy.trained_samples == 150


def test_policy_acts_as_the_training_environment_maps_it(policy: PPOPolicy) -> None:
    wrapped = training_env(policy.config)
    assert isinstance(wrapped, gym.ActionWrapper)
    scaling = wrapped.env
    assert isinstance(scaling, ScaledObservation)
    for s in _states(10, 1):
        unit, _ = policy.actor.predict(scaling.observation(s.astype(np.float32)), deterministic=True)
        assert np.allclose(policy.action(s), wrapped.action(unit), atol=1e-6)


def test_policy_files_round_trip_and_corrupt_files_are_refused(policy: PPOPolicy, tmp_path: Path) -> None:
    path = tmp_path / "ppo.npz"
    policy.save(path)
    loaded = PPOPolicy.load(path)
    assert loaded.config == policy.config
    assert loaded.trained_samples == policy.trained_samples
    for s in _states(20, 2):
        assert np.array_equal(loaded.action(s), policy.action(s))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a readable"):
        PPOPolicy.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, metadata=np.array('{"policy_kind": "bnn"}'))
    with pytest.raises(ValueError, match="not a 'ppo_policy'"):
        PPOPolicy.load(other)
    arrays = dict(np.load(path, allow_pickle=False))
    name = next(k for k in arrays if k.endswith("action_net.weight"))
    arrays[name] = arrays[name][:, :-1]
    np.savez(tmp_path / "cut.npz", **arrays)
    with pytest.raises(ValueError, match="do not fit"):
        PPOPolicy.load(tmp_path / "cut.npz")


def test_policy_plays_a_game_through_the_game_loop(policy: PPOPolicy) -> None:
    game = play_game(7, policy, PlayConfig(tower=SMALL.tower, max_pushes=2))
    assert isinstance(game, GameRecord)
    assert 1 <= len(game.pushes) <= 2
    for record in game.pushes:
        for sample in record.samples:
            assert np.all(np.isfinite(sample.action))
