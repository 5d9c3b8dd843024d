"""A belief over the whole tower: the probability that each block is loose, learned from
exploration and updated by every push of a game.

Which blocks of a layer are loose goes together: the layer above rests on a layer's highest
blocks, and a block below the line through the two supporting high points carries nothing. So a
stuck middle means loose sides more often than not, and two loose sides mean a stuck middle. The
load on the supporting blocks grows with the weight above, and with it the force a supporting
block needs to slide. :class:`LayerPatterns` models this as a categorical distribution over a
layer's eight loose/stuck patterns (left, middle, right), one per band of load (the blocks above
the layer, in layers' worth: the tower's own layers above it, plus the blocks since placed on top
from at or below it, less those dropped from above it), each shrunk towards the distribution of
all layers; a push shows its block's state with a small error rate. Beside it, per band, is the
risk of a push: the chance that the tower falls on it (a block dropped, the tower toppled). Both
are fitted on exploration runs (:meth:`LayerPatterns.fit`, EM over the first push of each
block): the pushes' ends and motions and the extractions' ends only, never the simulation's
heights. Layers are independent given their load: the blocks of the layer above span a layer and
rest on its highest blocks whatever their own heights.

:class:`TowerBelief` is one game's belief: each playable layer's posterior over its patterns,
updated by :meth:`TowerBelief.observe` after every push, its prior following the layer's load as
blocks move to the top (:meth:`TowerBelief.remove`). Extracting a loose block leaves its layer's
pattern as it was (it carried nothing); what a layer's remaining blocks can hold is
:meth:`TowerBelief.unsupported`.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import logsumexp, softmax

from jenga_core.files import write_text
from jenga_core.game.exploration import MOVABLE_DISPLACEMENT
from jenga_core.primitives.records import ExtractionEnd, ExtractionRecord, PushEnd, PushRecord
from jenga_core.sim.blocks import BlockId, Position, TowerSpec

PATTERNS = np.array(list(itertools.product((0, 1), repeat=3)), dtype=float)
"""Shape (8, 3): pattern k's loose flags (1 loose) of the left, middle and right block."""
N_PATTERNS = len(PATTERNS)
PROBS_DIMS = 2
"""A model's ``probs`` are (depth bands, patterns)."""
DAMAGED = frozenset({"block_dropped", "tower_toppled"})
"""Tower endings a push risks (the termination criteria's, by name)."""
LOOSE_ENDS = frozenset({PushEnd.EXTRACTABLE, PushEnd.GOAL, PushEnd.MAX_DISTANCE, PushEnd.UNGRASPABLE})
"""Push ends that show the block slid out: it came out far enough (or the finger ran its whole
length behind it)."""
FILE_FORMAT = "jenga-tower-belief"
FILE_NAME = "tower_belief.json"
"""The belief's file in a model folder."""


def push_outcome(record: PushRecord, movable_displacement: float = MOVABLE_DISPLACEMENT) -> bool | None:
    """What a push showed of its block: loose (True: it slid ``movable_displacement`` or came
    out), stuck (False: the force limit or a retraction stopped it short, or the tower moved with
    it until the perturbation stop: the load runs through it), or nothing (None: the finger never
    reached it)."""
    if record.end == PushEnd.NO_ACCESS:
        return None
    if record.end in LOOSE_ENDS:
        return True
    if record.end == PushEnd.PERTURBATION:
        return False
    return bool(record.displacement >= movable_displacement)


@dataclass
class TowerLoad:
    """The blocks above each layer of a tower of ``layers`` as its game or exploration goes: the
    tower's own, plus each block taken from at or below a layer and placed on top, less each one
    taken from above it that dropped off the tower."""

    layers: int
    moved: list[tuple[int, bool]] = field(default_factory=list)
    """Each block taken out: its layer, and whether it stayed on the tower (placed on top)."""

    def took(self, record: ExtractionRecord) -> None:
        """Hear an extraction (a refused grasp moves nothing)."""
        if record.end != ExtractionEnd.NOT_EXTRACTABLE:
            self.moved.append((record.layer, record.end != ExtractionEnd.DROPPED))

    def above(self, layer: int) -> int:
        """Blocks resting above ``layer`` now."""
        n = 3 * (self.layers - 1 - layer)
        for origin, kept in self.moved:
            if kept and origin <= layer:
                n += 1
            elif not kept and origin > layer:
                n -= 1
        return n

    def depth(self, layer: int) -> int:
        """The load on ``layer`` in layers' worth of blocks (a count of layers)."""
        return self.above(layer) // 3


@dataclass(frozen=True)
class LayerObservation:
    """What the pushes of one layer showed: its depth (the load on it when its first block was
    pushed, :meth:`TowerLoad.depth`) and the loose flag of each position pushed (None: not
    pushed, or nothing shown)."""

    depth: int
    loose: tuple[bool | None, bool | None, bool | None]


def loaded_pushes(
    pushes: Sequence[PushRecord], extractions: Sequence[ExtractionRecord], layers: int
) -> Iterator[tuple[PushRecord, int]]:
    """One tower's pushes in order, each with the load on its layer when it was pushed
    (:meth:`TowerLoad.depth`). ``extractions`` are the tower's in order; each follows the push of
    its block."""
    load = TowerLoad(layers)
    pending = list(extractions)
    for record in pushes:
        yield record, load.depth(record.layer)
        if pending and (pending[0].layer, pending[0].position) == (record.layer, record.position):
            load.took(pending.pop(0))


def layer_observations(
    pushes: Sequence[PushRecord], extractions: Sequence[ExtractionRecord], layers: int
) -> list[LayerObservation]:
    """The layers one tower's pushes touched, each block's first informative push (a block is
    pushed once in a game or an exploration; a later push of it would see a changed tower), with
    the load on the layer at its first push (:func:`loaded_pushes`)."""
    seen: dict[int, list[bool | None]] = {}
    depth: dict[int, int] = {}
    for record, load in loaded_pushes(pushes, extractions, layers):
        outcome = push_outcome(record)
        if outcome is not None:
            row = seen.setdefault(record.layer, [None, None, None])
            depth.setdefault(record.layer, load)
            if row[record.position] is None:
                row[record.position] = outcome
    return [LayerObservation(depth[layer], (row[0], row[1], row[2])) for layer, row in sorted(seen.items())]


def push_risks(
    pushes: Sequence[PushRecord], extractions: Sequence[ExtractionRecord], layers: int, termination: str | None
) -> list[tuple[int, bool]]:
    """Each push of one tower that reached its block: the load on its layer then
    (:func:`loaded_pushes`), and whether the tower fell on it (the tower's last push, its run
    ended by :data:`DAMAGED`)."""
    last = len(pushes) - 1
    return [
        (load, k == last and termination in DAMAGED)
        for k, (record, load) in enumerate(loaded_pushes(pushes, extractions, layers))
        if record.end != PushEnd.NO_ACCESS
    ]


@dataclass(frozen=True)
class FitConfig:
    """How :meth:`LayerPatterns.fit` fits: bands of load ``band`` layers' worth wide,
    ``shrinkage`` layers' worth of the all-layers distribution added to each band (and
    ``risk_shrinkage`` pushes' worth of the all-bands risk to each band's risk), a
    Beta(``error_prior``) prior on the error rate and ``min_error`` its floor (a game's pushes
    are not exploration's: the MPC retracts, the perturbation stop cuts pushes short, so no push
    is trusted beyond it), ``iterations`` of EM at most."""

    band: int = 3
    shrinkage: float = 4.0
    risk_shrinkage: float = 20.0
    """Pushes' worth of the all-bands risk added to each band's."""
    error_prior: tuple[float, float] = (2.0, 38.0)
    min_error: float = 0.02
    iterations: int = 200
    tolerance: float = 1e-9

    def __post_init__(self) -> None:
        if self.band < 1:
            raise ValueError(f"band must be at least 1 layer, got {self.band}")
        if self.shrinkage <= 0:
            raise ValueError(f"shrinkage must be positive, got {self.shrinkage}")
        if not 0 < self.min_error < 0.5:  # noqa: PLR2004 (a push no better than a coin)
            raise ValueError(f"min_error must be in (0, 0.5), got {self.min_error}")
        if min(self.error_prior) <= 0:
            raise ValueError(f"error_prior must be two positive numbers, got {self.error_prior}")


@dataclass(frozen=True)
class LayerPatterns:
    """The fitted model: ``probs`` (bands, 8), each band's distribution over the patterns
    (:data:`PATTERNS`), band ``b`` holding depths ``[b * band, (b + 1) * band)``; ``error`` the
    chance that a push shows the opposite of its block's state; ``layers`` of the towers it was
    fitted on; ``layers_seen`` and ``pushes_seen`` the data; ``log_likelihood`` per observed push;
    ``risk`` (bands,) the chance that the tower falls on a push in each band (zero: unknown)."""

    probs: np.ndarray
    error: float
    band: int
    layers: int
    risk: np.ndarray = field(default_factory=lambda: np.zeros(0))
    layers_seen: int = 0
    pushes_seen: int = 0
    log_likelihood: float = float("nan")
    config: FitConfig = field(default_factory=FitConfig)

    @staticmethod
    def uniform(layers: int = 18, band: int = 3, error: float = 0.05) -> LayerPatterns:
        """The model of no data: every pattern equally likely at every depth (P(loose) 0.5)."""
        bands = -(-layers // band)
        return LayerPatterns(np.full((bands, N_PATTERNS), 1.0 / N_PATTERNS), error, band, layers, np.zeros(bands))

    @staticmethod
    def fit(
        observations: Sequence[LayerObservation],
        layers: int,
        config: FitConfig | None = None,
        risks: Sequence[tuple[int, bool]] = (),
    ) -> LayerPatterns:
        """EM over the layers' observations: responsibilities over the patterns, then each band's
        distribution (its responsibilities plus ``shrinkage`` of the all-layers one), the
        all-layers distribution (Dirichlet(1)) and the error rate (its Beta prior). ``risks``:
        each push's load and whether the tower fell on it (:func:`push_risks`), for the bands'
        risks (the all-bands rate with a Beta(1, 1) prior, ``risk_shrinkage`` of it in each)."""
        config = config or FitConfig()
        bands = -(-layers // config.band)
        risk = _band_risks(risks, bands, config)
        if not observations:
            return replace(LayerPatterns.uniform(layers, config.band), risk=risk)
        band_of = np.array([min(o.depth // config.band, bands - 1) for o in observations])
        shown = np.array([[v is not None for v in o.loose] for o in observations], dtype=float)  # (n, 3)
        flags = np.array([[bool(v) for v in o.loose] for o in observations], dtype=float)
        # mismatches[i, k]: pushes of layer i that pattern k contradicts
        mismatch = np.einsum("ij,kj->ik", shown * flags, 1 - PATTERNS) + np.einsum(
            "ij,kj->ik", shown * (1 - flags), PATTERNS
        )
        n_shown = shown.sum(axis=1, keepdims=True)
        pooled = np.full(N_PATTERNS, 1.0 / N_PATTERNS)
        probs = np.tile(pooled, (bands, 1))
        error = config.error_prior[0] / sum(config.error_prior)
        previous = -np.inf
        log_lik = float("nan")
        for _ in range(config.iterations):
            log_obs = mismatch * np.log(error) + (n_shown - mismatch) * np.log1p(-error)
            joint = np.log(probs[band_of]) + log_obs
            norm = logsumexp(joint, axis=1, keepdims=True)
            resp = np.exp(joint - norm)
            log_lik = float(norm.sum())
            pooled = (resp.sum(axis=0) + 1.0) / (len(resp) + N_PATTERNS)
            for b in range(bands):
                mine = resp[band_of == b]
                probs[b] = (mine.sum(axis=0) + config.shrinkage * pooled) / (len(mine) + config.shrinkage)
            a, b_ = config.error_prior
            wrong = float((resp * mismatch).sum())
            error = (wrong + a - 1.0 + 1e-12) / (float(shown.sum()) + a + b_ - 2.0)
            error = float(np.clip(error, config.min_error, 0.5))
            if log_lik - previous < config.tolerance:
                break
            previous = log_lik
        pushes = int(shown.sum())
        return LayerPatterns(
            probs=probs,
            error=error,
            band=config.band,
            layers=layers,
            layers_seen=len(observations),
            pushes_seen=pushes,
            log_likelihood=log_lik / max(pushes, 1),
            config=config,
            risk=risk,
        )

    def band_of(self, depth: int) -> int:
        return min(max(depth, 0) // self.band, len(self.probs) - 1)

    def risk_at(self, depth: int) -> float:
        """The chance that the tower falls on a push of a layer under ``depth`` layers' worth."""
        return float(self.risk[self.band_of(depth)]) if len(self.risk) else 0.0

    def prior(self, depth: int) -> np.ndarray:
        """The pattern distribution (8,) of a layer under ``depth`` layers' worth of blocks."""
        return self.probs[self.band_of(depth)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FILE_FORMAT,
            "version": 1,
            "probs": self.probs.tolist(),
            "error": self.error,
            "band": self.band,
            "layers": self.layers,
            "layers_seen": self.layers_seen,
            "pushes_seen": self.pushes_seen,
            "log_likelihood": self.log_likelihood,
            "risk": self.risk.tolist(),
            "config": asdict(self.config),
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> LayerPatterns:
        if d.get("format") != FILE_FORMAT:
            raise ValueError(f"not a tower belief file (format {d.get('format')!r})")
        probs = np.asarray(d["probs"], dtype=float)
        if probs.ndim != PROBS_DIMS or probs.shape[1] != N_PATTERNS or not np.allclose(probs.sum(axis=1), 1.0):
            raise ValueError(f"tower belief probs must be (bands, {N_PATTERNS}) rows summing to 1")
        cfg = dict(d.get("config", {}))
        if "error_prior" in cfg:
            cfg["error_prior"] = tuple(cfg["error_prior"])
        return LayerPatterns(
            probs=probs,
            error=float(d["error"]),
            band=int(d["band"]),
            layers=int(d["layers"]),
            layers_seen=int(d.get("layers_seen", 0)),
            pushes_seen=int(d.get("pushes_seen", 0)),
            log_likelihood=float(d.get("log_likelihood", float("nan"))),
            config=FitConfig(**cfg),
            risk=np.asarray(d.get("risk", []), dtype=float),
        )

    def save(self, path: Path) -> Path:
        """Write the model as JSON, whole or not at all."""
        write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @staticmethod
    def load(path: Path) -> LayerPatterns:
        return LayerPatterns.from_dict(json.loads(path.read_text()))


def _band_risks(risks: Sequence[tuple[int, bool]], bands: int, config: FitConfig) -> np.ndarray:
    """Each band's risk: its falls plus ``risk_shrinkage`` of the all-bands rate, over its pushes
    plus ``risk_shrinkage`` (zeros without data)."""
    if not risks:
        return np.zeros(bands)
    band = np.array([min(d // config.band, bands - 1) for d, _ in risks])
    fell = np.array([f for _, f in risks], dtype=float)
    pooled = (fell.sum() + 1.0) / (len(fell) + 2.0)
    counts = np.bincount(band, minlength=bands).astype(float)
    falls = np.bincount(band, weights=fell, minlength=bands)
    return (falls + config.risk_shrinkage * pooled) / (counts + config.risk_shrinkage)


class TowerBelief:
    """One game's belief over a tower (``spec``) under ``model``: what each playable layer's
    pushes showed, as log-likelihoods over its patterns (playable layers, 8), and the tower's
    load, which sets each layer's prior."""

    def __init__(self, model: LayerPatterns, spec: TowerSpec) -> None:
        self.model = model
        self.spec = spec
        self.playable_layers = spec.layers - spec.config.untouchable_top_layers
        self.log_lik = np.zeros((self.playable_layers, N_PATTERNS))
        self.load = TowerLoad(spec.layers)
        self.removed: set[BlockId] = set()
        """Blocks taken out of the tower (extracted)."""
        self._depth: dict[int, int] = {}
        self._log_error = (np.log(model.error), np.log1p(-model.error))

    def observe(self, block: BlockId, record: PushRecord) -> None:
        """Fold in what ``record`` (a push of ``block``) showed."""
        outcome = push_outcome(record)
        if outcome is None or block.layer >= self.playable_layers:
            return
        self._depth.setdefault(block.layer, self.load.depth(block.layer))
        agrees = PATTERNS[:, int(block.position)] == float(outcome)
        log_wrong, log_right = self._log_error
        self.log_lik[block.layer] += np.where(agrees, log_right, log_wrong)

    def remove(self, block: BlockId, record: ExtractionRecord) -> None:
        """``block`` left its layer (``record``: placed on top, or dropped)."""
        self.removed.add(block)
        self.load.took(record)

    def risk(self, block: BlockId) -> float:
        """The chance that the tower falls on a push of ``block`` now (the model's band risk)."""
        return self.model.risk_at(self.load.depth(block.layer))

    def depth(self, layer: int) -> int:
        """The load the prior of ``layer`` is taken at: at its first push (as in the fit), or now."""
        return self._depth.get(layer, self.load.depth(layer))

    def posterior(self, layer: int) -> np.ndarray:
        """The pattern distribution (8,) of ``layer``."""
        return np.asarray(softmax(np.log(self.model.prior(self.depth(layer))) + self.log_lik[layer]))

    def loose(self) -> np.ndarray:
        """P(loose) of every block (3 * layers,), by block index; NaN above the playable layers."""
        out = np.full(3 * self.spec.layers, np.nan)
        probs = np.array([self.posterior(layer) for layer in range(self.playable_layers)]) @ PATTERNS
        out[: 3 * self.playable_layers] = probs.reshape(-1)
        return out

    def information(self, block: BlockId) -> float:
        """What a push of ``block`` teaches about the other two blocks of its layer: the mutual
        information (nats) between its outcome and their loose/stuck states, under the push's
        error rate."""
        post = self.posterior(block.layer)
        pos = int(block.position)
        others = [p for p in range(3) if p != pos]
        code = (PATTERNS[:, others[0]] * 2 + PATTERNS[:, others[1]]).astype(int)
        err = self.model.error
        joint = np.zeros((2, 4))  # P(outcome, others' pattern)
        for y in (0, 1):
            like = np.where(PATTERNS[:, pos] == y, 1.0 - err, err)
            np.add.at(joint[y], code, post * like)
        p_y = joint.sum(axis=1, keepdims=True)
        p_o = joint.sum(axis=0, keepdims=True)
        mask = joint > 0
        total = float((joint[mask] * np.log(joint[mask] / (p_y @ p_o)[mask])).sum())
        return max(total, 0.0)

    def fragile(self, block: BlockId) -> bool:
        """Whether a push of ``block`` balances the tower on one line: taking it out would leave
        its layer holding the layer above on its middle block alone, or its layer already rests
        on a layer left with its middle alone (a push then rocks the layer on that line)."""
        middle = BlockId(block.layer, Position.MIDDLE)
        left = {BlockId(block.layer, p) for p in Position} - self.removed - {block}
        if left == {middle}:
            return True
        if block.layer == 0:
            return False
        below = {BlockId(block.layer - 1, p) for p in Position} - self.removed
        return below == {BlockId(block.layer - 1, Position.MIDDLE)}

    def unsupported(self, block: BlockId) -> bool:
        """Whether taking ``block`` out would leave its layer holding the layer above on one
        outer block alone (the layer above then tips over its edge), or on nothing."""
        left = {BlockId(block.layer, p) for p in Position} - self.removed - {block}
        return not left or (len(left) == 1 and next(iter(left)).position != Position.MIDDLE)
