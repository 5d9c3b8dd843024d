"""Transitions ``(s_t, a_t, s_{t+1})`` for fitting dynamics models, with each sample's push,
the pushed block's layer and position, and its concept once the clustering has labelled it.

Built from the trial database (:meth:`TransitionSet.from_store`) or from arrays. Rows keep
the order they were recorded in (run, push, step), so ``take_first(n)`` is "the first n
exploration samples", the budget of a learning curve.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np

from jenga_core.concepts.clustering import ConceptSet
from jenga_core.concepts.features import concept_features
from jenga_core.primitives.records import ACTION_DIM, STATE_DIM, PushRecord
from jenga_core.store.store import TrialStore

UNLABELLED = -1
"""Concept code of a sample the clustering has not labelled."""


@dataclass(frozen=True)
class TransitionSet:
    """Rows of transitions. ``states`` and ``next_states`` (n, 9) in STATE_FIELDS order,
    ``actions`` (n, 3) in ACTION_FIELDS order, push frame, SI units; ``push`` (n,) an id shared
    by the samples of one push; ``step`` (n,) the sample's index in its push; ``layer`` and
    ``position`` (n,) the pushed block (layer 0 at the bottom; position 0 left, 1 middle,
    2 right); ``concepts`` (n,) Concept codes or :data:`UNLABELLED`."""

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    push: np.ndarray
    step: np.ndarray
    layer: np.ndarray
    position: np.ndarray
    concepts: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.states)
        shapes = {
            "states": (n, STATE_DIM),
            "actions": (n, ACTION_DIM),
            "next_states": (n, STATE_DIM),
            "push": (n,),
            "step": (n,),
            "layer": (n,),
            "position": (n,),
            "concepts": (n,),
        }
        for name, shape in shapes.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"TransitionSet.{name} must have shape {shape}, got {got}")
        for name in ("states", "actions", "next_states"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"TransitionSet.{name} has non-finite values")

    def __len__(self) -> int:
        return len(self.states)

    @classmethod
    def from_arrays(
        cls,
        states: np.ndarray,
        actions: np.ndarray,
        next_states: np.ndarray,
        *,
        push: np.ndarray | None = None,
        step: np.ndarray | None = None,
        layer: np.ndarray | None = None,
        position: np.ndarray | None = None,
        concepts: np.ndarray | None = None,
    ) -> TransitionSet:
        """Transitions from arrays; missing columns default to one push, layer 0, middle, unlabelled."""
        n = len(states)

        def col(values: np.ndarray | None, default: int | np.ndarray) -> np.ndarray:
            return np.asarray(values if values is not None else np.broadcast_to(default, (n,)), dtype=np.int64)

        return cls(
            states=np.asarray(states, dtype=float),
            actions=np.asarray(actions, dtype=float),
            next_states=np.asarray(next_states, dtype=float),
            push=col(push, 0),
            step=col(step, np.arange(n)),
            layer=col(layer, 0),
            position=col(position, 1),
            concepts=col(concepts, UNLABELLED),
        )

    @classmethod
    def from_pushes(cls, records: Iterable[PushRecord]) -> TransitionSet:
        """The samples of pushes in memory (push ids 0, 1, ... in order)."""
        rows = [(k, r, s) for k, r in enumerate(records) for s in r.samples]
        if not rows:
            raise ValueError("the pushes have no samples")
        return cls.from_arrays(
            np.array([s.state for _, _, s in rows]),
            np.array([s.action for _, _, s in rows]),
            np.array([s.next_state for _, _, s in rows]),
            push=np.array([k for k, _, _ in rows]),
            step=np.array([s.step for _, _, s in rows]),
            layer=np.array([r.layer for _, r, _ in rows]),
            position=np.array([r.position for _, r, _ in rows]),
        )

    @classmethod
    def from_store(cls, store: TrialStore, run_ids: int | Iterable[int]) -> TransitionSet:
        """Every sample of the given runs, in recorded order."""
        samples = store.run_samples(run_ids)
        pushes = store.push_blocks(np.unique(samples.push_id).tolist())
        layer = np.array([pushes[int(p)][0] for p in samples.push_id], dtype=np.int64)
        position = np.array([pushes[int(p)][1] for p in samples.push_id], dtype=np.int64)
        return cls.from_arrays(
            samples.state,
            samples.action,
            samples.next_state,
            push=samples.push_id,
            step=samples.step,
            layer=layer,
            position=position,
        )

    @property
    def labelled(self) -> bool:
        return bool(len(self)) and bool(np.all(self.concepts != UNLABELLED))

    def with_concepts(self, concepts: np.ndarray) -> TransitionSet:
        """The same rows labelled with ``concepts`` (n,) Concept codes."""
        return replace(self, concepts=np.asarray(concepts, dtype=np.int64))

    def features(self) -> np.ndarray:
        """The clustering features x_t of every row, (n, 17) (:mod:`jenga_core.concepts.features`)."""
        return concept_features(self.states, self.actions, self.next_states)

    def labelled_by(self, concepts: ConceptSet) -> TransitionSet:
        """The same rows, each labelled with its most probable concept."""
        return self.with_concepts(concepts.classify(self.features()))

    def take(self, index: np.ndarray) -> TransitionSet:
        """The rows at ``index`` (integer indices or a boolean mask)."""
        return TransitionSet(
            **{name: getattr(self, name)[index] for name in self.__dataclass_fields__},
        )

    def take_first(self, n: int) -> TransitionSet:
        """The first ``n`` rows in recorded order (a sample budget)."""
        if n < 1:
            raise ValueError(f"take_first needs n >= 1, got {n}")
        return self.take(np.arange(min(n, len(self))))

    def push_ids(self) -> np.ndarray:
        """The distinct push ids, in recorded order."""
        _, first = np.unique(self.push, return_index=True)
        return self.push[np.sort(first)]

    def split_pushes(self, fraction: float, rng: np.random.Generator) -> tuple[TransitionSet, TransitionSet]:
        """Split by whole pushes: about ``fraction`` of the pushes in the first part."""
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction must be in (0, 1), got {fraction}")
        ids = self.push_ids()
        chosen = rng.permutation(ids)[: max(1, round(fraction * len(ids)))]
        mask = np.isin(self.push, chosen)
        return self.take(mask), self.take(~mask)
