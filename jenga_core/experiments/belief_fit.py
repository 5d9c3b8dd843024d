"""Fitting the tower belief (:class:`~jenga_core.game.tower_belief.LayerPatterns`) from
exploration runs in the trial store: each tower's pushes in recorded order, the first block
pushes of each layer folded into layer observations.

A training fits it beside the HMA model on the same data (the pushes of its first ``samples``),
so that every trained model can choose its blocks by belief; ``jenga fit-belief`` fits one for
any model folder, the shipped one included.
"""

from __future__ import annotations

from collections.abc import Sequence

from jenga_core.game.tower_belief import FitConfig, LayerObservation, LayerPatterns, layer_observations, push_risks
from jenga_core.primitives.records import PushEnd
from jenga_core.sim.blocks import TowerConfig
from jenga_core.store.errors import StoreError
from jenga_core.store.schema import RunKind
from jenga_core.store.store import TrialStore


def belief_observations(
    store: TrialStore, runs: Sequence[int], pushes: int | None = None, layers: int | None = None
) -> tuple[list[LayerObservation], list[tuple[int, bool]]]:
    """The layer observations and the push risks (:func:`push_risks`) of the exploration
    ``runs``' towers, from their first ``pushes`` pushes that reached a block (all when None), in
    recorded order. A tower cut short by the budget did not fall within it."""
    for rid in runs:
        info = store.get_run(rid)
        if info.kind != RunKind.EXPLORATION:
            raise StoreError(f"run {rid} is a {info.kind.value} run, not an exploration")
    layers = layers or TowerConfig().layers
    observations: list[LayerObservation] = []
    risks: list[tuple[int, bool]] = []
    left = pushes
    for tower in store.tower_outcomes(list(runs)):
        records = [p for p in tower.pushes if p.end != PushEnd.NO_ACCESS]
        termination = tower.termination
        if left is not None:
            if len(records) > left:
                termination = None
            records, left = records[:left], max(left - len(records), 0)
        observations += layer_observations(records, tower.extractions, layers)
        risks += push_risks(records, tower.extractions, layers, termination)
        if left == 0:
            break
    return observations, risks


def fit_belief(
    store: TrialStore,
    runs: Sequence[int],
    pushes: int | None = None,
    config: FitConfig | None = None,
) -> LayerPatterns:
    """The tower belief fitted on the exploration ``runs`` (their first ``pushes`` pushes)."""
    layers = TowerConfig().layers
    observations, risks = belief_observations(store, runs, pushes, layers)
    return LayerPatterns.fit(observations, layers, config, risks)
