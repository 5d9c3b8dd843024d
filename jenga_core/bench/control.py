"""``jenga bench control``: HMA control decisions per second (one inference update and one MPC
decision), on one thread.

The decisions are those of :class:`~jenga_core.control.hma.HMAController` over synthetic pushes
whose states come from the model itself (4 steps of "no block", then "easy move"), so a
decision costs what it costs in a game, without the simulation. ``jenga bench control`` runs it
with the shipped HMA model and the exact inference engine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.control.hma import HMAConfig, HMAController
from jenga_core.inference.belief import Belief, ConceptInference, PushBuffer
from jenga_core.models.protocol import DynamicsModel
from jenga_core.primitives.push import PushObservation
from jenga_core.primitives.records import RETRACT_THRESHOLD, STATE_DIM, ActionIndex, StateIndex
from jenga_core.sim.blocks import BlockId, Position

NO_BLOCK_STEPS = 4
"""Steps at the start of each synthetic push whose states the model samples as "no block", a count."""


class _TimedInference:
    """Wraps an engine and adds up the seconds spent in ``posterior``."""

    def __init__(self, inner: ConceptInference) -> None:
        self.inner = inner
        self.config = inner.config
        self.seconds = 0.0

    def posterior(self, buffer: PushBuffer) -> Belief:
        t0 = time.perf_counter()
        belief = self.inner.posterior(buffer)
        self.seconds += time.perf_counter() - t0
        return belief


@dataclass(frozen=True)
class ControlBench:
    """Figures of the HMA control loop on one thread.

    ``decisions_per_second``: decisions over the time spent in ``act`` (inference and MPC);
    ``inference_ms`` / ``mpc_ms``: mean milliseconds a decision in each part; ``samples`` and
    ``horizon``: the MPC's batch; ``concepts_rolled_out``: the mean number of concepts each
    sequence was rolled out under (1 to 4: the belief's concepts above ``min_belief``).
    """

    decisions: int
    seconds: float
    decisions_per_second: float
    inference_ms: float
    mpc_ms: float
    samples: int
    horizon: int
    concepts_rolled_out: float
    model: str
    inference: str


def bench_control(
    model: DynamicsModel,
    inference: ConceptInference,
    config: HMAConfig | None = None,
    *,
    pushes: int = 4,
    steps: int = 30,
    seed: int = 0,
) -> ControlBench:
    """Time ``pushes`` synthetic pushes of ``steps`` decisions each (see the module docstring).

    Run it on one core (e.g. ``OMP_NUM_THREADS=1``) to measure one core.
    """
    engine = _TimedInference(inference)
    config = config or HMAConfig()
    controller = HMAController(model, engine, config)
    rng = np.random.default_rng(seed)
    block = BlockId(5, Position.MIDDLE)
    state0 = np.zeros(STATE_DIM)
    state0[StateIndex.Q_Z] = 0.08
    state0[StateIndex.J_X] = -0.0455
    decisions = 0
    act_seconds = 0.0
    rolled: list[int] = []
    for _ in range(pushes):
        controller.start(block)
        s = state0.copy()
        for step in range(steps):
            obs = PushObservation(block, step, s, 0.001 * step, float(s[0]))
            t0 = time.perf_counter()
            action = controller.act(obs)
            act_seconds += time.perf_counter() - t0
            decisions += 1
            if action[ActionIndex.V] >= RETRACT_THRESHOLD:
                break
            rolled.append(len(controller.plans[-1].concepts))
            concept = Concept.NO_BLOCK if step < NO_BLOCK_STEPS else Concept.EASY_MOVE
            s = model.sample(s[None], action[None], np.array([int(concept)]), rng)[0, 0]
    inference_seconds = engine.seconds
    return ControlBench(
        decisions=decisions,
        seconds=act_seconds,
        decisions_per_second=decisions / act_seconds,
        inference_ms=1000.0 * inference_seconds / decisions,
        mpc_ms=1000.0 * (act_seconds - inference_seconds) / decisions,
        samples=config.mpc.samples,
        horizon=config.mpc.horizon,
        concepts_rolled_out=float(np.mean(rolled)) if rolled else float("nan"),
        model=type(model).__name__,
        inference=type(engine.inner).__name__,
    )
