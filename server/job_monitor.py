"""The monitor of a job: what an experiment tells as it runs (progress, phases, each new tower,
each push step) goes to the job's event stream, the session's live state and the live viewers;
a game's belief over its tower goes to the viewers that show it (viser colours the session's
blocks by it).

Where no model steers the pushes (an exploration), a watching model's belief is computed for
the people watching; it does not steer the push. While the job runs its progress is kept now
and then as its run's result, so a lab that stops mid-run leaves it in the database.
"""

from __future__ import annotations

import logging
import time
from dataclasses import replace

import numpy as np

from jenga_core.concepts.concept import Concept
from jenga_core.experiments.monitor import StepInfo
from jenga_core.inference.belief import ConceptInference, OnlineBelief
from jenga_core.primitives.records import StateIndex
from jenga_core.sim.tower import TowerSim
from jenga_core.store.errors import StoreError
from jenga_core.store.store import TrialStore
from server.job import Job
from server.live.events import LiveSink, SampleEvent, tower_belief_sinks
from server.sessions import Session

log = logging.getLogger(__name__)

CONCEPT_NAMES = tuple(c.label for c in Concept)
PROGRESS_EVERY = 5.0
"""Seconds between two progress documents a job keeps as its run's result while it runs."""
PHASE_FRACTION_STEP = 1e-3
"""The least change of a phase's fraction that goes out again as a progress event."""


class JobMonitor:
    """The :class:`~jenga_core.experiments.monitor.Monitor` of a job: progress and steps go to
    the job's stream, the session's live state and the live viewers."""

    def __init__(
        self,
        job: Job,
        sink: LiveSink,
        session: Session | None,
        watcher: ConceptInference | None = None,
        store: TrialStore | None = None,
    ) -> None:
        self.job = job
        self.sink = sink
        self.session = session
        self.store = store
        """Where the job's progress is kept as its run's result while it runs (None: not kept)."""
        self._kept = time.monotonic()
        self.samples = 0
        self.watcher = None if watcher is None else OnlineBelief(watcher)
        """Where the experiment infers nothing (exploration), the belief a model would hold,
        for people watching: it does not steer the push."""

    def opened(self, run_id: int, total: int, unit: str) -> None:
        self.job.total, self.job.unit = total, unit
        self.job.emit("progress", self.job.progress())

    def advanced(self, n: int = 1) -> None:
        self.job.done += n
        self.job.fraction = 0.0
        self.job.emit("progress", self.job.progress())
        now = time.monotonic()
        if self.store is not None and self.job.run_id is not None and now - self._kept >= PROGRESS_EVERY:
            self._kept = now
            progress = self.job.progress()
            try:
                self.store.record_result(self.job.run_id, {"progress": progress, "samples_streamed": self.samples})
            except StoreError:
                log.exception("keeping the progress of run %s", self.job.run_id)

    def phase(self, text: str, fraction: float = 0.0) -> None:
        """A new phase: kept on the job and sent as a progress event (once per change, so a
        phase told at every push step costs one event)."""
        job = self.job
        if text == job.phase and abs(fraction - job.fraction) < PHASE_FRACTION_STEP:
            return
        job.phase, job.fraction = text, fraction
        job.emit("progress", job.progress())

    def watch(self, sim: TowerSim) -> None:
        if self.session is not None:
            self.session.attach(sim)
        self.job.emit("tower", {"seed": sim.spec.seed, "layers": sim.spec.layers})

    def stepped(self, info: StepInfo) -> None:
        run_id = self.job.run_id
        if run_id is None:
            return
        info_source = None if info.belief is None else "controller"
        if info.belief is None and self.watcher is not None:
            info = replace(info, belief=self.watcher.step(info.push, info.state, info.action).probs)
            info_source = "watching model"
        if self.session is not None:
            self.session.stepped(run_id, info)
        s = info.state
        belief = None if info.belief is None else tuple(float(b) for b in info.belief)
        event = SampleEvent(
            run_id=run_id,
            push=info.push,
            sample=info.step,
            global_sample=self.samples,
            force=(float(s[StateIndex.F_X]), float(s[StateIndex.F_Y])),
            displacement=float(s[StateIndex.Q_X]),
            perturbation=float(s[StateIndex.P]),
            belief=belief,
            concepts=CONCEPT_NAMES,
        )
        self.samples += 1
        self.job.samples = self.samples
        self.job.first_sample.set()
        self.sink.sample(event)
        layer, position = divmod(info.block, 3)
        self.job.emit(
            "sample",
            {
                "push": info.push,
                "step": info.step,
                "block": [layer, position],
                "force": list(event.force),
                "displacement_mm": 1000 * event.displacement,
                "perturbation_mm": 1000 * event.perturbation,
                "belief": None if belief is None else dict(zip(CONCEPT_NAMES, belief, strict=True)),
                "belief_source": info_source,
            },
        )

    def believed(self, loose: np.ndarray) -> None:
        """The game's belief over its tower (on the worker that plays it): a copy to each viewer
        that shows it, for this session's tower. A viewer that fails is logged, never raised
        into the game."""
        if self.session is None:
            return
        shown = np.array(loose, dtype=np.float64)
        for sink in tower_belief_sinks(self.sink):
            try:
                sink.tower_belief(str(self.session.id), shown)
            except Exception:
                log.exception("tower-belief sink %s failed", type(sink).__name__)

    def stop_requested(self) -> bool:
        return self.job.cancel_requested.is_set()
