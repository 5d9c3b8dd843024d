"""The model-free baseline: PPO (stable-baselines3) on :class:`~jenga_core.baselines.ppo_env.JengaPushEnv`.

The paper ran OpenAI's PPO on the state vector ``s_t`` with the supplement's reward, updating
the policy every 150 samples ("shorter training cycles did not yield convergent policies"), on
a new random tower each run. Here: stable-baselines3's PPO with an ``MlpPolicy`` on the CPU,
``n_steps = 150`` samples an update (75 from each of two environments stepped together, an SB3
vector environment) and SB3's defaults otherwise, except ``batch_size = 75`` (SB3's 64 does
not divide 150; 75 is the nearest divisor, two minibatches an epoch). Two fixed transformations
sit between the environment and the network, as SB3 recommends: each state field divided by
a fixed scale (:data:`OBSERVATION_SCALE`, so that millimetres and newtons are both of order 1)
and the action rescaled to [-1, 1].

:class:`PPOPolicy` is the trained actor, used deterministically (the Gaussian's mean): a
:class:`~jenga_core.primitives.push.PushPolicy` and a
:class:`~jenga_core.game.play.GameController`, so :func:`jenga_core.game.play.play_game`
plays it like any controller. Its files are one ``.npz`` of the network's weights with a JSON
``metadata`` entry, read with ``allow_pickle=False``: nothing is unpickled on load (SB3's own
``PPO.save``/``PPO.load`` zip unpickles the spaces and schedules it stores; it is not used).
The file holds the actor for play only, not the optimiser's state to resume training.

Training seeds SB3 with ``set_random_seed`` (Python's, NumPy's and PyTorch's global generators,
as SB3 does); loading a policy leaves the global PyTorch generator as it was.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Self

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import DummyVecEnv

from jenga_core.baselines.ppo_env import JengaPushEnv, JengaPushEnvConfig, action_bounds
from jenga_core.models.model_file import read_model_file, write_model_file
from jenga_core.primitives.push import PushObservation, PushPolicy
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM, PushRecord
from jenga_core.sim.blocks import BlockId

FORMAT_VERSION = 1
POLICY_KIND = "ppo_policy"

OBSERVATION_SCALE: tuple[float, ...] = (0.01, 0.001, 0.1, 0.1, 1.0, 1.0, 0.001, 0.01, 0.001)
"""What one network input unit is for each state field (``records.STATE_FIELDS``): q_x in
centimetres, q_y in millimetres, q_z in decimetres, q_theta in 0.1 rad, forces in newtons,
p in millimetres, J_x in centimetres, J_y in millimetres."""
MIN_PPO_SAMPLES = 2
"""Fewest samples in a rollout and in a minibatch: SB3's PPO normalises advantages over them, a count."""


@dataclass(frozen=True)
class PPOConfig:
    """PPO on the tower: the environment, SB3's hyper-parameters and the input scaling."""

    env: JengaPushEnvConfig = field(default_factory=JengaPushEnvConfig)
    n_steps: int = 150
    """Samples per policy update (the paper's 150), over all environments."""
    n_envs: int = 2
    """Environments stepped together (an SB3 vector environment, one process): each update
    gathers ``n_steps / n_envs`` samples from each, so the policy runs on batches of ``n_envs``."""
    batch_size: int = 75
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of the actor and, separately, of the critic (tanh, SB3's default)."""
    observation_scale: tuple[float, ...] = OBSERVATION_SCALE
    seed: int = 0
    """Seed of training when :func:`train_ppo` is given none."""

    def __post_init__(self) -> None:
        if self.n_steps < MIN_PPO_SAMPLES:
            raise ValueError(f"PPOConfig.n_steps must be >= {MIN_PPO_SAMPLES}, got {self.n_steps}")
        if self.n_envs < 1 or self.n_steps % self.n_envs:
            raise ValueError(f"PPOConfig.n_envs must be >= 1 and divide n_steps {self.n_steps}, got {self.n_envs}")
        if self.batch_size < MIN_PPO_SAMPLES:
            raise ValueError(f"PPOConfig.batch_size must be >= {MIN_PPO_SAMPLES}, got {self.batch_size}")
        if len(self.observation_scale) != STATE_DIM or min(self.observation_scale) <= 0:
            raise ValueError(f"PPOConfig.observation_scale needs {STATE_DIM} positive scales")
        if not self.net_arch or min(self.net_arch) < 1:
            raise ValueError("PPOConfig.net_arch needs at least one layer of at least one unit")


class ScaledObservation(gym.ObservationWrapper[np.ndarray, np.ndarray, np.ndarray]):
    """Divides each observation field by a fixed positive ``scale`` (same shape as the observation)."""

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray], scale: tuple[float, ...]) -> None:
        super().__init__(env)
        self.scale = np.asarray(scale, dtype=np.float32)
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or space.shape != self.scale.shape:
            raise ValueError(f"ScaledObservation needs a Box observation space of shape {self.scale.shape}")
        self.observation_space = gym.spaces.Box(space.low / self.scale, space.high / self.scale, dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return (np.asarray(observation, dtype=np.float32) / self.scale).astype(np.float32)


def training_env(config: PPOConfig) -> gym.Env[np.ndarray, np.ndarray]:
    """The environment as the network sees it: scaled observations, actions in [-1, 1]."""
    env = ScaledObservation(JengaPushEnv(config.env), config.observation_scale)
    low = -np.ones(ACTION_DIM, dtype=np.float32)
    return gym.wrappers.RescaleAction(env, low, -low)


ProgressCallback = Callable[[int, int], None]
"""Told ``(samples done, samples asked for)`` after every environment step of training; an
exception it raises (a cancel) stops training and propagates."""


class _Progress(BaseCallback):
    def __init__(self, progress: ProgressCallback, total: int) -> None:
        super().__init__()
        self._progress = progress
        self._total = total

    def _on_step(self) -> bool:
        self._progress(self.num_timesteps, self._total)
        return True


def learn_ppo(
    make_env: Callable[[], gym.Env[np.ndarray, np.ndarray]],
    config: PPOConfig,
    samples: int,
    seed: int,
    progress: ProgressCallback | None = None,
) -> tuple[ActorCriticPolicy, int]:
    """Train SB3's PPO (``MlpPolicy``, CPU) on ``config.n_envs`` copies of any Box-in, Box-out
    environment ``make_env()`` (SB3 seeds copy ``i`` with ``seed + i``) for ``samples`` steps
    in all, with ``config``'s hyper-parameters (its ``env`` and scaling are not used here).
    Returns the trained actor-critic and the samples it used.

    SB3 always completes a rollout, so ``samples`` is rounded up to a whole number of updates;
    a budget under ``n_steps`` makes one update on ``samples`` steps (rounded up to a multiple
    of ``n_envs``). The environments are closed at the end.
    """
    if samples < MIN_PPO_SAMPLES:
        raise ValueError(f"PPO needs at least {MIN_PPO_SAMPLES} samples, got {samples}")
    n_envs = config.n_envs
    n_steps = -(-min(config.n_steps, samples) // n_envs)
    env = DummyVecEnv([make_env] * n_envs)
    model = PPO(
        "MlpPolicy",
        env,
        learning_rate=config.learning_rate,
        n_steps=n_steps,
        batch_size=min(config.batch_size, n_steps * n_envs),
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        max_grad_norm=config.max_grad_norm,
        policy_kwargs={"net_arch": list(config.net_arch)},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    try:
        model.learn(total_timesteps=samples, callback=None if progress is None else _Progress(progress, samples))
    finally:
        env.close()
    policy = model.policy
    if not isinstance(policy, ActorCriticPolicy):
        raise TypeError(f"SB3 built a {type(policy).__name__}, not an ActorCriticPolicy")
    policy.set_training_mode(False)
    return policy, int(model.num_timesteps)


def train_ppo(
    config: PPOConfig, samples: int, seed: int | None = None, progress: ProgressCallback | None = None
) -> PPOPolicy:
    """Train PPO on new random towers for ``samples`` environment steps (push samples; a
    retract is a step too), seeded by ``seed`` (``config.seed`` when None)."""
    seed = config.seed if seed is None else seed
    config = replace(config, seed=seed)
    actor, used = learn_ppo(lambda: training_env(config), config, samples, seed, progress)
    return PPOPolicy(actor, config, trained_samples=used)


class PPOPolicy:
    """A trained PPO actor as a push policy and a game controller (deterministic: the mean action).

    ``act`` scales ``obs.state`` (9,) by the config's ``observation_scale``, runs the actor and
    maps its action from [-1, 1] to ``(phi, w, v)`` in the environment's bounds (radians,
    metres, flag). ``start`` gives the environment's ``start_contact``. ``trained_samples``:
    the samples it was trained on.
    """

    def __init__(self, actor: ActorCriticPolicy, config: PPOConfig, trained_samples: int = 0) -> None:
        self.actor = actor
        self.config = config
        self.trained_samples = trained_samples
        self._scale = np.asarray(config.observation_scale, dtype=np.float32)
        self._low, self._high = (b.astype(float) for b in action_bounds(config.env))

    # -- PushPolicy ----------------------------------------------------------------------
    def start(self, block: BlockId) -> float:
        return self.config.env.start_contact

    def act(self, obs: PushObservation) -> np.ndarray:
        return self.action(obs.state)

    def action(self, state: np.ndarray) -> np.ndarray:
        """The action ``(phi, w, v)`` (3,) for the state ``s_t`` (9,)."""
        state = np.asarray(state, dtype=np.float32).reshape(STATE_DIM)
        unit, _ = self.actor.predict(state / self._scale, deterministic=True)
        unit = np.clip(np.asarray(unit, dtype=float).reshape(ACTION_DIM), -1.0, 1.0)
        return np.asarray(self._low + (unit + 1.0) / 2.0 * (self._high - self._low))

    # -- GameController --------------------------------------------------------------------
    def begin_push(self, block: BlockId) -> PushPolicy:
        return self

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        return None

    # -- files -------------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        """Write the actor-critic's weights to one ``.npz`` with a JSON ``metadata`` entry
        (format version, kind, the config, field names, trained samples)."""
        meta: dict[str, Any] = {
            "config": asdict(self.config),
            "trained_samples": self.trained_samples,
        }
        arrays = {f"w:{k}": v.detach().cpu().numpy() for k, v in self.actor.state_dict().items()}
        write_model_file(path, POLICY_KIND, FORMAT_VERSION, meta, arrays, kind_key="policy_kind")

    @classmethod
    def load(cls, path: Path) -> Self:
        """Read a policy written by :meth:`save` (no pickle). Raises ValueError on a corrupt
        file, another kind of file or another format version."""
        meta, arrays = read_model_file(path, POLICY_KIND, FORMAT_VERSION, "PPO policy", kind_key="policy_kind")
        try:
            config = _ppo_config(meta["config"])
            trained = int(meta.get("trained_samples", 0))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: incomplete PPO policy file ({exc!r})") from exc
        weights = {k[2:]: torch.from_numpy(v.copy()) for k, v in arrays.items() if k.startswith("w:")}
        actor = _actor(config)
        try:
            actor.load_state_dict(weights, strict=True)
        except RuntimeError as exc:
            raise ValueError(f"{path}: the weights do not fit the network of its config ({exc})") from exc
        actor.set_training_mode(False)
        return cls(actor, config, trained_samples=trained)


def _actor(config: PPOConfig) -> ActorCriticPolicy:
    """An actor-critic shaped as training builds it for ``config`` (weights to be loaded);
    building it leaves the global PyTorch generator as it was."""
    env = training_env(config)
    with torch.random.fork_rng(devices=[]):
        actor = ActorCriticPolicy(
            env.observation_space, env.action_space, lambda _: 0.0, net_arch=list(config.net_arch)
        )
    env.close()
    return actor


def _ppo_config(d: dict[str, Any]) -> PPOConfig:
    """Rebuild a :class:`PPOConfig` from its ``asdict`` form (JSON: nested objects, lists)."""
    config = _config_from(PPOConfig(), d)
    assert isinstance(config, PPOConfig)
    return config


def _config_from(default: Any, value: Any) -> Any:
    """The config dataclass ``default`` with the fields of its ``asdict`` form ``value``: each
    field takes the type of its default (a nested config, a tuple, a number); a field the file
    lacks keeps its default; an optional field (``X | None``) takes None, or the type ``X``."""
    if not isinstance(value, dict):
        raise TypeError(f"{type(default).__name__}: expected an object, got {type(value).__name__}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(default):
        if f.name not in value:
            continue
        old, raw = getattr(default, f.name), value[f.name]
        if raw is None:
            kwargs[f.name] = None
            continue
        if old is None:
            kinds = [k for k in typing.get_args(typing.get_type_hints(type(default))[f.name]) if k is not type(None)]
            if len(kinds) != 1:
                raise TypeError(f"{type(default).__name__}.{f.name}: cannot tell the type of its value")
            kind: Callable[..., Any] = kinds[0]
            old = kind() if isinstance(kind, type) and dataclasses.is_dataclass(kind) else kind(raw)
        if dataclasses.is_dataclass(old):
            kwargs[f.name] = _config_from(old, raw)
        elif isinstance(old, tuple):
            if not isinstance(raw, list):
                raise TypeError(f"{type(default).__name__}.{f.name}: expected a list, got {type(raw).__name__}")
            kwargs[f.name] = tuple(raw)
        else:
            kwargs[f.name] = type(old)(raw)
    return dataclasses.replace(default, **kwargs)
