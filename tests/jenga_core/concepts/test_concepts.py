from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from jenga_core.concepts.clustering import ConceptConfig, ConceptSet, draw_samples, fit_concepts
from jenga_core.concepts.concept import Concept
from jenga_core.concepts.consistency import check_consistency, learn_concepts
from jenga_core.concepts.features import FEATURE_DIM, FEATURE_FIELDS, concept_features, feature_index
from jenga_core.concepts.naming import name_cluster
from jenga_core.concepts.plot import plot_concepts
from jenga_core.primitives.records import ACTION_FIELDS, STATE_FIELDS
from tests.jenga_core.concepts.synthetic import synthetic_pushes


@pytest.fixture(scope="module")
def pushes() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s, a, s1, push, truth = synthetic_pushes(60, np.random.default_rng(3))
    return concept_features(s, a, s1), push, truth


def _mean(motion: float, force: float) -> np.ndarray:
    m = np.zeros(FEATURE_DIM)
    m[feature_index("dq_x")] = motion
    m[feature_index("f_x")] = force
    return m


def test_features_are_the_papers_groups() -> None:
    s, a, s1, _, _ = synthetic_pushes(3, np.random.default_rng(0))
    x = concept_features(s, a, s1)
    assert x.shape == (len(s), 17)
    qx, fx = STATE_FIELDS.index("q_x"), STATE_FIELDS.index("f_x")
    assert np.allclose(x[:, feature_index("dq_x")], s1[:, qx] - s[:, qx])
    assert np.allclose(x[:, feature_index("df_x")], s1[:, fx] - s[:, fx])
    assert np.allclose(x[:, feature_index("a_phi")], a[:, ACTION_FIELDS.index("phi")])
    assert FEATURE_FIELDS[12:14] == ("J_x", "J_y")
    with pytest.raises(ValueError, match="expected states"):
        concept_features(s[:, :8], a, s1)


def test_names_come_from_force_and_motion() -> None:
    assert name_cluster(_mean(0.0, 0.01)) == Concept.NO_BLOCK
    assert name_cluster(_mean(0.00005, 0.9)) == Concept.NO_MOVE
    assert name_cluster(_mean(0.001, 0.1)) == Concept.EASY_MOVE
    assert name_cluster(_mean(0.0007, 0.6)) == Concept.HARD_MOVE


def test_draws_per_push_balance_short_and_long_pushes() -> None:
    push = np.repeat([0, 1], [100, 4])  # a long push and a short one
    idx = draw_samples(push, 2000, np.random.default_rng(0))
    share_short = np.mean(push[idx] == 1)
    assert 0.45 < share_short < 0.55
    uniform = draw_samples(push, 80, np.random.default_rng(0), "uniform")
    assert len(set(uniform.tolist())) == 80


def test_mixture_recovers_four_known_behaviours(pushes: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    x, push, truth = pushes
    report = check_consistency(x, push, seed=0, repeats=10)
    assert report.complete >= 7, report
    chosen, _ = learn_concepts(x, push, seed=0, repeats=10)
    assert chosen.complete
    accuracy = np.mean(chosen.classify(x) == truth)
    assert accuracy > 0.9, accuracy
    by_name = {Concept[c.concept.upper().replace(" ", "_")]: c for c in report.concepts}
    assert by_name[Concept.NO_MOVE].force_mean > by_name[Concept.HARD_MOVE].force_mean > 0.3
    assert by_name[Concept.EASY_MOVE].motion_mean > 0.0008
    assert by_name[Concept.EASY_MOVE].motion_sd < 0.0002


def test_names_and_labels_do_not_depend_on_the_order_of_the_clusters(
    pushes: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    x, push, _ = pushes
    cs = fit_concepts(x, push, seed=4)
    shuffled = replace(cs, clusters=tuple(reversed(cs.clusters)))
    assert [c.concept for c in shuffled.clusters] != [c.concept for c in cs.clusters]
    np.testing.assert_array_equal(shuffled.classify(x), cs.classify(x))
    for cluster in cs.clusters:
        assert name_cluster(cluster.mean) == cluster.concept


def test_concept_set_round_trips_and_rejects_bad_files(
    pushes: tuple[np.ndarray, np.ndarray, np.ndarray], tmp_path: Path
) -> None:
    x, push, _ = pushes
    cs = fit_concepts(x, push, seed=0)
    path = tmp_path / "concepts.json"
    cs.save(path)
    back = ConceptSet.load(path)
    assert np.array_equal(back.classify(x), cs.classify(x))
    assert np.allclose(back.concept_probabilities(x), cs.concept_probabilities(x))
    path.write_text("{not json")
    with pytest.raises(ValueError, match="cannot read"):
        ConceptSet.load(path)
    path.write_text('{"format": "something-else"}')
    with pytest.raises(ValueError, match="not a concept set"):
        ConceptSet.load(path)


def test_bad_config_and_input_raise(pushes: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    x, push, _ = pushes
    with pytest.raises(ValueError, match="n_samples"):
        ConceptConfig(n_samples=1)
    with pytest.raises(ValueError, match="features must be"):
        fit_concepts(x[:, :5], push, seed=0)
    with pytest.raises(ValueError, match="at least 2"):
        fit_concepts(x[:1], push[:1], seed=0)


def test_figure_3_is_written(pushes: tuple[np.ndarray, np.ndarray, np.ndarray], tmp_path: Path) -> None:
    x, push, _ = pushes
    out = plot_concepts(fit_concepts(x, push, seed=0), x, tmp_path / "fig3.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
