"""A Gymnasium environment over the simulated tower for the PPO baseline (Materials and Methods,
"Reinforcement Learning"; the reward of the Supplementary Materials).

An episode is a run on one new random tower, played as :func:`jenga_core.game.play.play_game`
plays a game: pick an untried playable block at random, push it 1 mm a sample under the
agent's actions, extract and place it when it is out past the extraction trigger, go on to the
next untried block. One environment step is one push sample:

- observation: the state ``s_t`` (9,) float32 (``records.STATE_FIELDS``, push frame, SI units),
  as the paper passes it to PPO, nothing else;
- action: ``a_t = (phi, w, v)`` (3,): heading in radians within ``±push.max_heading``, contact
  location in metres within the narrowest block's contact range, retract flag in
  [``retract_low``, 1] (``v >= 0.5`` retracts, as in the push primitive);
- reward: the supplement's ``R = sum_i (b1 dx_i - b2 D1(p_i) - b3 D2(p_i)) + b4 D3`` per block
  (:func:`sample_reward`, :func:`grasp_reward`; the units are mapped in :class:`RewardConfig`);
- terminated when the tower has toppled or a block has dropped (checked after every sample and
  every extraction, :func:`jenga_core.game.termination.check`) or every playable block has been
  tried; truncated after ``max_steps`` steps.

A push ends by the force limit, the agent's retract, its full travel, or the block out past the
extraction trigger; the environment then retracts the finger, extracts and places the block when
due, and begins the next untried block's push, whose first state is the next observation.

The push is driven a sample at a time by the push primitive's own
:class:`~jenga_core.primitives.push.SteppedPush` (what :func:`jenga_core.primitives.push.push`
runs): for the same actions it gives the same samples as the primitive (a test checks).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from jenga_core.game.play import extract_succeeded
from jenga_core.game.termination import Termination, TerminationConfig, check
from jenga_core.primitives.extract import ExtractConfig, TopLayout, extract_place
from jenga_core.primitives.push import CONTACT_MARGIN, PushConfig, SteppedPush
from jenga_core.primitives.records import (
    RETRACT_THRESHOLD,
    STATE_DIM,
    ExtractionRecord,
    PushEnd,
    PushRecord,
    StateIndex,
)
from jenga_core.sim.blocks import BlockId, TowerConfig, TowerSpec
from jenga_core.sim.physics import PhysicsConfig
from jenga_core.sim.tower import FingerConfig, TowerSim


@dataclass(frozen=True)
class RewardConfig:
    """The supplement's reward ``R = sum_i (b1 dx_i - b2 D1(p_i) - b3 D2(p_i)) + b4 D3``.

    ``D1 = p`` for ``moderate < p < large`` (else 0), ``D2 = large_value`` for ``p > large``
    (else 0), ``D3 = 1`` when the block was securely grasped at the end of its push.

    Units: the paper's gains go with a displacement in millimetres (a 1 mm sample of a sliding
    block earns 0.1, a whole push to the trigger about 3.4, the grasp 4) and a perturbation in
    its own unit where "0.4 refers to displacements exceeding 20 mm for the entire tower". Our
    ``p`` is the tower's mean block displacement in metres (``TowerSim.tower_perturbation``,
    rotations entering through the radius of gyration), so ``p_paper = p / perturbation_unit``
    with ``perturbation_unit = 0.020 / 0.4 = 0.05`` m: the moderate band is 4 mm to 20 mm of
    mean displacement, the large penalty above 20 mm. ``dx_i`` is the positive part of the
    block's advance along its long axis (push frame ``q_x``) over the sample.
    """

    gains: tuple[float, float, float, float] = (0.1, 0.2, 100.0, 4.0)
    """``b = (b1, b2, b3, b4)``."""
    moderate: float = 0.08
    """Lower end of the moderate-perturbation band (paper units)."""
    large: float = 0.4
    """Perturbation above which the large penalty applies (paper units)."""
    large_value: float = 100.0
    """``D2`` above ``large``."""
    displacement_unit: float = 0.001
    """Metres per unit of ``dx`` (millimetres)."""
    perturbation_unit: float = 0.05
    """Metres of our ``p`` per unit of the paper's ``p``."""


def sample_reward(dx: float, p: float, config: RewardConfig) -> float:
    """A sample's term of the reward, ``b1 dx - b2 D1(p) - b3 D2(p)``: ``dx`` the block's
    advance over the sample (metres, push frame x), ``p`` the tower perturbation after it
    (metres)."""
    b1, b2, b3, _ = config.gains
    p_paper = p / config.perturbation_unit
    d1 = p_paper if config.moderate < p_paper < config.large else 0.0
    d2 = config.large_value if p_paper > config.large else 0.0
    return float(b1 * max(dx, 0.0) / config.displacement_unit - b2 * d1 - b3 * d2)


def grasp_reward(grasped: bool, config: RewardConfig) -> float:
    """The end-of-push term ``b4 D3``: ``b4`` when the block was securely grasped (the
    extraction pulled it out clear, :func:`jenga_core.game.play.extract_succeeded`), else 0."""
    return float(config.gains[3]) if grasped else 0.0


@dataclass(frozen=True)
class JengaPushEnvConfig:
    """Everything that decides the environment besides its seed (SI units)."""

    tower: TowerConfig = field(default_factory=TowerConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    finger: FingerConfig = field(default_factory=FingerConfig)
    push: PushConfig = field(default_factory=PushConfig)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    settle_time: float = 1.0
    """Simulated seconds a new tower settles before play, s."""
    start_contact: float = 0.0
    """Contact location ``w`` of each push's pre-contact pose, metres (the face's centre)."""
    max_steps: int = 1000
    """Steps (samples) after which an episode is truncated."""
    retract_low: float = -1.0
    """Lower bound of the retract flag ``v`` in the action space (its upper bound is 1; ``v >= 0.5``
    retracts). The paper gives no range. With [0, 1] the threshold sits at the middle of the
    range, so PPO's initial policy (SB3's Gaussian around the middle of the rescaled space)
    retracts at every other millimetre and seldom reaches a block; with [-1, 1] it retracts
    at about a third of the steps (jenga_core/DECISIONS.md, "PPO's action space")."""

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"JengaPushEnvConfig.max_steps must be >= 1, got {self.max_steps}")
        if not self.retract_low < RETRACT_THRESHOLD:
            raise ValueError(f"JengaPushEnvConfig.retract_low must be < {RETRACT_THRESHOLD}, got {self.retract_low}")
        if contact_range(self) <= 0:
            raise ValueError("the narrowest block leaves no contact range for the fingertip")


def contact_range(config: JengaPushEnvConfig) -> float:
    """Largest ``|w|`` (metres) allowed on every block the tower config can draw: half the
    narrowest block's width less the fingertip's radius and the push primitive's
    :data:`~jenga_core.primitives.push.CONTACT_MARGIN`."""
    return config.tower.spread.width.low / 2 - config.finger.radius - CONTACT_MARGIN


def action_bounds(config: JengaPushEnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """The action space's bounds ``(low, high)``, each (3,) float32: ``phi`` (radians),
    ``w`` (metres), ``v`` (the retract flag, from ``retract_low`` to 1)."""
    h, c = config.push.max_heading, contact_range(config)
    low = np.array([-h, -c, config.retract_low], dtype=np.float32)
    return low, np.array([h, c, 1.0], dtype=np.float32)


class JengaPushEnv(gym.Env[np.ndarray, np.ndarray]):
    """The tower as a Gymnasium environment, one push sample a step (see the module docstring).

    ``reset(seed=..., options={"tower_seed": s})`` builds a new tower: from ``s`` when given,
    else from a seed drawn from the environment's ``np_random``, which also draws the order of
    the blocks and the extraction slots, so a seed repeats an episode exactly. A step's ``info``:
    ``block`` (the block this step pushed, e.g. ``"L05M"``), ``push_end`` (a ``PushEnd`` value
    when this step ended its push, else None), ``extraction`` (an ``ExtractionEnd`` value when
    it extracted, else None), ``termination`` (a ``Termination`` value once the episode is
    over). :attr:`pushes` and :attr:`extractions` keep the episode's records.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium's class attribute)

    def __init__(self, config: JengaPushEnvConfig | None = None) -> None:
        super().__init__()
        self.config = config or JengaPushEnvConfig()
        low, high = action_bounds(self.config)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(STATE_DIM,), dtype=np.float32)
        self.sim: TowerSim | None = None
        self.tower_seed: int | None = None
        self.pushes: list[PushRecord] = []
        self.extractions: list[ExtractionRecord] = []
        self.termination: Termination | None = None
        self._push: SteppedPush | None = None
        self._layout = TopLayout(first_layer=0)
        self._untried: list[BlockId] = []
        self._steps = 0

    # -- gymnasium API -------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._drop_push()
        cfg = self.config
        given = (options or {}).get("tower_seed")
        tower_seed = int(given) if given is not None else int(self.np_random.integers(2**31 - 1))
        spec = TowerSpec.sample(tower_seed, cfg.tower)
        self.sim = TowerSim(spec, cfg.physics, cfg.finger, settle_time=cfg.settle_time)
        self.tower_seed = tower_seed
        self._layout = TopLayout(first_layer=spec.layers)
        self._untried = spec.playable_blocks()
        self.pushes = []
        self.extractions = []
        self.termination = None
        self._steps = 0
        if not self._begin_next_push():
            raise RuntimeError(f"tower {tower_seed}: no playable block can be reached")
        return self._observation(), {"tower_seed": tower_seed, "block": str(self._active().block)}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.sim is None or self._push is None or self.termination is not None:
            raise RuntimeError("call reset() before step(), and again after an episode ended")
        push, sim, cfg = self._push, self.sim, self.config
        state = push.state
        n_before = len(push.samples)
        end = push.step(np.asarray(action))
        reward = 0.0
        if len(push.samples) > n_before:
            next_state = push.state
            reward = sample_reward(
                float(next_state[StateIndex.Q_X] - state[StateIndex.Q_X]), float(next_state[StateIndex.P]), cfg.reward
            )
        info: dict[str, Any] = {"block": str(push.block), "push_end": None, "extraction": None, "termination": None}
        observation = push.state
        self.termination = check(sim, cfg.termination)
        if end is not None:
            info["push_end"] = str(end)
        if self.termination is not None:
            self.pushes.append(push.abandon())
            self._push = None
        elif end is not None:
            record = push.finish()
            self.pushes.append(record)
            self._push = None
            self.termination = check(sim, cfg.termination)
            if self.termination is None and end == PushEnd.EXTRACTABLE:
                extraction = extract_place(sim, push.block, self._layout, self.np_random, cfg.extract)
                self.extractions.append(extraction)
                info["extraction"] = str(extraction.end)
                reward += grasp_reward(extract_succeeded(extraction), cfg.reward)
                self.termination = check(sim, cfg.termination)
            if self.termination is None:
                if self._begin_next_push():
                    observation = self._active().state
                else:
                    self.termination = Termination.ALL_EXPLORED
        self._steps += 1
        terminated = self.termination is not None
        info["termination"] = None if self.termination is None else str(self.termination)
        truncated = not terminated and self._steps >= cfg.max_steps
        return observation.astype(np.float32), reward, terminated, truncated, info

    def close(self) -> None:
        self._drop_push()
        self.sim = None
        super().close()

    # -- inside ----------------------------------------------------------------------------
    def _active(self) -> SteppedPush:
        if self._push is None:
            raise RuntimeError("no push in progress")
        return self._push

    def _observation(self) -> np.ndarray:
        return self._active().state.astype(np.float32)

    def _drop_push(self) -> None:
        if self._push is not None:
            self._push.abandon()
            self._push = None

    def _begin_next_push(self) -> bool:
        """Begin the push of the next untried block that can be reached; False if none is left.
        Blocks whose pre-contact pose is blocked are recorded as ``no_access`` pushes (and any push
        that ends before its first step, as one with no travel would, is finished at once)."""
        assert self.sim is not None
        cfg = self.config
        while self._untried:
            block = self._untried.pop(int(self.np_random.integers(len(self._untried))))
            push = SteppedPush(
                self.sim, block, cfg.start_contact, cfg.push, extract_displacement=cfg.extract.trigger_displacement
            )
            if push.end is None:
                self._push = push
                return True
            self.pushes.append(push.finish())
        return False
