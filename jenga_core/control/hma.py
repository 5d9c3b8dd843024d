"""The HMA push controller: inference over the block's concept, then MPC through the
concept-conditioned model (Materials and Methods, "Probabilistic Inference and MPC Control").

Every step the controller adds the newest observed transition to the push's
:class:`~jenga_core.inference.belief.PushBuffer`, asks the :class:`ConceptInference` for the
belief, and plans with :func:`jenga_core.control.mpc.plan` from the belief's state estimate:

- every concept of probability at least ``min_belief`` is rolled out as a hypothesis of what
  the block is, and a sequence's Q and R cost is the belief-weighted mean over the hypotheses
  (the perturbation term dropped);
  along each hypothesis the belief is carried by the same Gaussian likelihood as inference
  (:func:`~jenga_core.control.mpc.rollout_concepts`);
- the cost adds
  ``no_move_weight`` times the predicted P(no move) after each rollout step, summed over the
  horizon: actions that make the block look stuck are penalised;
- the perturbation term: ``p_weight`` on the predicted tower perturbation ``p``. The paper's main
  text gives the MPC a cost on perturbing the tower; its supplement says the HMA controller drops
  it. The default keeps it (0.3, the main text's P, see :attr:`HMAConfig.p_weight`); 0 is the
  supplement's controller;
- retraction (``v = 1``) is decided in contact: beliefs formed before the fingertip has reached
  the block (its travel past the standoff, :attr:`HMAConfig.contact_travel`) do not count, since
  a block the fingertip has not touched looks stuck to every concept. With ``retraction="belief"``
  it retracts once P(no move) has been above ``retract_threshold`` for ``retract_consecutive``
  consecutive steps in contact, counted only after ``min_steps`` transitions; with
  ``retraction="mpc"`` the rollouts choose ``v``: it retracts when holding still over the horizon
  (the present state's cost, no motion, no no-move cost) is cheaper than the best push.

Observation noise: by default (``noise_rng=None``) the controller sees the states exactly, as
the paper's simulated robot did. Given a generator it adds Gaussian noise with
``InferenceConfig.observation_std()`` to every state it observes, while the simulation's
physics keeps the ground truth, as the real robot's noisy sensing would. Given a
:class:`StateObserver` (``observer``), the controller sees whatever the observer estimates
instead (a robot session's perception and sensors; ``noise_rng`` is then unused): told of each
push as it starts (``begin_push``), asked for each state the policy sees (``observe``) and for
the state after the push's last sample (``end_push``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.control.mpc import MPCConfig, Plan, hold_cost, plan
from jenga_core.inference.belief import Belief, ConceptInference, PushBuffer
from jenga_core.models.protocol import DynamicsModel
from jenga_core.primitives.push import PushConfig, PushObservation, PushPolicy
from jenga_core.primitives.records import PushRecord
from jenga_core.sim.blocks import BlockId


class StateObserver(Protocol):
    """What the controller sees of the pushes instead of the true states: an estimator of the
    state ``s_t`` (9,) (records.STATE_FIELDS, push frame, SI units) from sensors."""

    def begin_push(self, block: BlockId) -> None:
        """A push of ``block`` starts (before its pre-contact motion)."""
        ...

    def observe(self, obs: PushObservation) -> np.ndarray:
        """The estimate (9,) of the state ``obs.state`` before the policy acts at step ``obs.step``
        (``obs.state`` is the truth: an emulator's observer may use it only for what its sensors
        measure, never as the estimate itself)."""
        ...

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        """The push has ended: the estimate (9,) of the state after its last sample
        (``record.samples[-1].next_state``), or None when it had no samples."""
        ...


@dataclass(frozen=True)
class HMAConfig:
    """The HMA controller: its MPC (whose ``p_weight`` it replaces by its own), the no-move cost,
    the perturbation cost and the retraction rule."""

    mpc: MPCConfig = field(default_factory=MPCConfig)
    p_weight: float = 0.3
    """P on the predicted tower perturbation (the MPC's cost units). 0.3 is the main text's cost
    on perturbing the tower; the supplement's HMA controller drops the term (0). The default
    follows the main text, which names tower perturbation as what the controller must avoid
    (the two score alike: ``jenga_core/DECISIONS.md``)."""
    retraction: Literal["belief", "mpc"] = "belief"
    """How the controller decides to retract: on the belief in "no move" (``retract_threshold``
    for ``retract_consecutive`` steps), or by the MPC's rollouts (holding still against pushing
    on); either only in contact."""
    contact_travel: float = PushConfig().standoff + PushConfig().step_length
    """Fingertip travel (m) from the pre-contact pose before which no retraction is decided: the
    standoff, and one step in contact."""
    no_move_weight: float = 3.0
    """Cost per unit of predicted P(no move) per look-ahead step (cost units of the MPC)."""
    min_belief: float = 0.02
    """Concepts less likely than this are not rolled out (the most likely one always is)."""
    retract_threshold: float = 0.9
    """Retract once P(no move) exceeds this..."""
    retract_consecutive: int = 3
    """...for this many consecutive steps. The push's force limit already stops a stuck block
    within two or three samples, so a retraction must be sure: with 0.7 for 2 steps a model
    trained on 100 samples retracted 22 moving blocks over 5 validation towers (seed 2000)
    and scored 10.0 a game; with 0.9 for 3 steps, 12.6."""
    min_steps: int = 3
    """...counting only steps with at least this many observed transitions."""

    def __post_init__(self) -> None:
        if not 0.0 < self.retract_threshold < 1.0:
            raise ValueError(f"HMAConfig.retract_threshold must be in (0, 1), got {self.retract_threshold}")
        if self.retract_consecutive < 1:
            raise ValueError("HMAConfig.retract_consecutive must be >= 1")
        if not (np.isfinite(self.p_weight) and self.p_weight >= 0):
            raise ValueError(f"HMAConfig.p_weight must be >= 0, got {self.p_weight}")
        if self.retraction not in ("belief", "mpc"):
            raise ValueError(f"HMAConfig.retraction must be 'belief' or 'mpc', got {self.retraction!r}")
        if not (np.isfinite(self.contact_travel) and self.contact_travel >= 0):
            raise ValueError(f"HMAConfig.contact_travel must be >= 0 m, got {self.contact_travel}")


class HMAController:
    """The HMA controller: a :class:`PushPolicy` for one push at a time, and a game controller
    (``begin_push`` / ``end_push``, :class:`jenga_core.game.play.GameController`).

    ``beliefs`` holds the belief at each step of the current push (the first before any
    transition); ``plans`` the MPC decision of each pushing step. Deterministic for a given
    ``config.mpc.seed``, noise generator and sequence of calls.
    """

    def __init__(
        self,
        model: DynamicsModel,
        inference: ConceptInference,
        config: HMAConfig | None = None,
        noise_rng: np.random.Generator | None = None,
        observer: StateObserver | None = None,
    ) -> None:
        if not model.uses_concepts:
            raise ValueError("the HMA controller needs a model that uses concepts")
        self.model = model
        self.inference = inference
        self.config = config or HMAConfig()
        self.noise_rng = noise_rng
        self.observer = observer
        self.rng = np.random.default_rng(self.config.mpc.seed)
        self._obs_std = inference.config.observation_std()
        self._obs_var = self._obs_std**2
        self._reset()

    def _reset(self) -> None:
        self._buffer: PushBuffer | None = None
        self._previous = np.array([0.0, self.config.mpc.start_contact])
        self._last_action = np.array([0.0, self.config.mpc.start_contact, 0.0])
        self._above = 0
        self.beliefs: list[Belief] = []
        self.plans: list[Plan] = []
        self.retracted = False

    # -- PushPolicy --------------------------------------------------------------------
    def start(self, block: BlockId) -> float:
        self._reset()
        if self.observer is not None:
            self.observer.begin_push(block)
        return self.config.mpc.start_contact

    def observe(self, state: np.ndarray) -> np.ndarray:
        """What the controller sees of a true state (9,): itself, or with sensor noise."""
        s = np.asarray(state, dtype=float)
        if self.noise_rng is None:
            return s.copy()
        return s + self.noise_rng.normal(0.0, 1.0, s.shape) * self._obs_std

    def act(self, obs: PushObservation) -> np.ndarray:
        y = self.observe(obs.state) if self.observer is None else np.asarray(self.observer.observe(obs), dtype=float)
        if self._buffer is None:
            self._buffer = PushBuffer(y)
        else:
            self._buffer.append(self._last_action, y)
        belief = self.inference.posterior(self._buffer)
        self.beliefs.append(belief)
        cfg = self.config
        # retraction is decided in contact only, on enough observed transitions
        deciding = obs.travel >= cfg.contact_travel - 1e-9 and len(self._buffer) >= cfg.min_steps
        sure = belief.prob(Concept.NO_MOVE) > cfg.retract_threshold
        self._above = self._above + 1 if deciding and sure else 0
        if cfg.retraction == "belief" and self._above >= cfg.retract_consecutive:
            return self._retract()
        p = plan(
            self.model,
            belief.state_mean,
            self._previous,
            cfg.mpc,
            self.rng,
            probs=belief.probs,
            observation_var=self._obs_var,
            no_move_weight=cfg.no_move_weight,
            p_weight=cfg.p_weight,
            min_prob=cfg.min_belief,
        )
        if cfg.retraction == "mpc" and deciding and hold_cost(belief.state_mean, cfg.mpc, cfg.p_weight) < p.cost:
            return self._retract()
        self.plans.append(p)
        self._previous = p.action[:2].copy()
        self._last_action = p.action.copy()
        return p.action

    def _retract(self) -> np.ndarray:
        self.retracted = True
        return np.array([self._previous[0], self._previous[1], 1.0])

    # -- beliefs -----------------------------------------------------------------------
    def belief_trace(self) -> np.ndarray:
        """P(concept) over the current push, (T + 1, 4) in Concept order once the push has ended
        (:meth:`end_push`): row t is the belief after t observed transitions, row 0 the prior."""
        return np.array([b.probs for b in self.beliefs]).reshape(-1, len(Concept))

    # -- GameController ----------------------------------------------------------------
    def begin_push(self, block: BlockId) -> PushPolicy:
        return self

    def end_push(self, record: PushRecord) -> np.ndarray | None:
        """The push's belief trace, with the belief after its last sample (a push that ended
        by force limit or extraction was not asked for an action after it). With an observer,
        the observer is told the push has ended and gives that last state."""
        if self.observer is not None:
            final = self.observer.end_push(record)
            if final is not None and self._buffer is not None and len(self.beliefs) == len(record.samples):
                self._buffer.append(self._last_action, np.asarray(final, dtype=float))
                self.beliefs.append(self.inference.posterior(self._buffer))
            return self.belief_trace()
        if self._buffer is not None and record.samples and len(self.beliefs) == len(record.samples):
            self._buffer.append(self._last_action, self.observe(record.samples[-1].next_state))
            self.beliefs.append(self.inference.posterior(self._buffer))
        return self.belief_trace()
