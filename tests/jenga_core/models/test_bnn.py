"""The BNN physics model: learns a toy physics, passes the model checker, files round-trip."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from jenga_core.concepts.concept import Concept
from jenga_core.models.bnn import FORMAT_VERSION, BayesianNN, BNNConfig
from jenga_core.models.transitions import TransitionSet
from jenga_core.primitives.records import STATE_FIELDS
from jenga_core.testing import check_dynamics_model, synthetic_transitions

QX = STATE_FIELDS.index("q_x")
FX = STATE_FIELDS.index("f_x")
TINY = BNNConfig(iterations=200, weight_draws=8)


@pytest.fixture(scope="module")
def train() -> TransitionSet:
    return synthetic_transitions(np.random.default_rng(11), pushes=40)


@pytest.fixture(scope="module")
def held_out() -> TransitionSet:
    return synthetic_transitions(np.random.default_rng(12), pushes=20)


@pytest.fixture(scope="module")
def fitted(train: TransitionSet) -> BayesianNN:
    model = BayesianNN(BNNConfig(iterations=3000, learning_rate=0.02))
    model.fit(train)
    return model


def test_learns_the_toy_physics_better_than_no_change(
    fitted: BayesianNN, train: TransitionSet, held_out: TransitionSet
) -> None:
    pred = fitted.predict(held_out.states, held_out.actions, held_out.concepts)
    change_sd = (train.next_states - train.states).std(axis=0)
    for i in (QX, FX):
        error = pred.mean[:, i] - held_out.next_states[:, i]
        change = held_out.next_states[:, i] - held_out.states[:, i]
        assert np.sqrt(np.mean(error**2)) < 0.5 * np.sqrt(np.mean(change**2)), STATE_FIELDS[i]
        ll = np.mean(-0.5 * (error / pred.std[:, i]) ** 2 - np.log(pred.std[:, i]))
        ll_still = np.mean(-0.5 * (change / change_sd[i]) ** 2 - np.log(change_sd[i]))
        assert ll > ll_still + 1.0, (STATE_FIELDS[i], ll, ll_still)
    assert np.isfinite(pred.log_likelihood(held_out.next_states)).all()


def test_the_concept_decides_motion_and_force(fitted: BayesianNN, held_out: TransitionSet) -> None:
    """In contact, 'easy move' predicts the block sliding ~1 mm, 'no move' a climbing force."""
    contact = held_out.take(held_out.concepts != Concept.NO_BLOCK)
    n = len(contact)
    easy = fitted.predict(contact.states, contact.actions, np.full(n, Concept.EASY_MOVE))
    stuck = fitted.predict(contact.states, contact.actions, np.full(n, Concept.NO_MOVE))
    slide = easy.mean[:, QX] - contact.states[:, QX]
    assert np.median(slide) > 0.0006
    assert np.median(stuck.mean[:, QX] - contact.states[:, QX]) < 0.0003
    assert np.median(stuck.mean[:, FX] - easy.mean[:, FX]) > 0.2


def test_fit_diagnostics(fitted: BayesianNN, tmp_path: Path) -> None:
    diag = fitted.diagnostics
    assert diag is not None
    assert diag.elbo.shape == (3000,)
    assert np.isfinite(diag.elbo).all()
    assert diag.elbo[-300:].mean() > diag.elbo[:300].mean()
    assert diag.seconds > 0.0
    assert not diag.minibatch
    fitted.save(tmp_path / "m.npz")
    back = BayesianNN.load(tmp_path / "m.npz").diagnostics
    assert back is not None and (back.seconds, back.rows, back.minibatch) == (diag.seconds, diag.rows, False)
    np.testing.assert_allclose(back.elbo, diag.elbo, rtol=1e-6)


def test_passes_the_model_checker(train: TransitionSet, tmp_path: Path) -> None:
    check_dynamics_model(lambda: BayesianNN(TINY), train.take_first(200), workdir=tmp_path)


def test_fit_rejects_unlabelled_or_empty_data(train: TransitionSet) -> None:
    with pytest.raises(ValueError, match="unlabelled"):
        BayesianNN(TINY).fit(train.with_concepts(np.full(len(train), -1)))
    with pytest.raises(ValueError, match="empty"):
        BayesianNN(TINY).fit(train.take(np.zeros(len(train), dtype=bool)))


def _rewrite_metadata(src: Path, dst: Path, **changes: object) -> None:
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays.pop("metadata")))
    meta.update(changes)
    np.savez(dst, metadata=np.array(json.dumps(meta)), **arrays)


def test_load_rejects_other_models_and_versions(fitted: BayesianNN, tmp_path: Path) -> None:
    path = tmp_path / "bnn.npz"
    fitted.save(path)
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist())[:3] == ["b1.npy", "b2.npy", "b3.npy"]
    _rewrite_metadata(path, tmp_path / "other.npz", model_kind="gaussian_process")
    with pytest.raises(ValueError, match="gaussian_process"):
        BayesianNN.load(tmp_path / "other.npz")
    _rewrite_metadata(path, tmp_path / "v9.npz", format_version=FORMAT_VERSION + 8)
    with pytest.raises(ValueError, match="version"):
        BayesianNN.load(tmp_path / "v9.npz")
    np.savez(tmp_path / "plain.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="metadata"):
        BayesianNN.load(tmp_path / "plain.npz")


def test_a_loaded_model_predicts_without_pymc(fitted: BayesianNN, held_out: TransitionSet, tmp_path: Path) -> None:
    """Prediction is NumPy only: loading and predicting never imports PyMC or PyTensor."""
    path = tmp_path / "bnn.npz"
    fitted.save(path)
    np.save(tmp_path / "s.npy", held_out.states[:16])
    np.save(tmp_path / "a.npy", held_out.actions[:16])
    np.save(tmp_path / "c.npy", held_out.concepts[:16])
    script = (
        "import sys, numpy as np\n"
        "from jenga_core.models.bnn import BayesianNN\n"
        f"d = {str(tmp_path)!r}\n"
        "m = BayesianNN.load(d + '/bnn.npz')\n"
        "p = m.predict(np.load(d + '/s.npy'), np.load(d + '/a.npy'), np.load(d + '/c.npy'))\n"
        "np.save(d + '/mean.npy', p.mean)\n"
        "print(sorted(k for k in sys.modules if k.split('.')[0] in ('pymc', 'pytensor')))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
    expected = fitted.predict(held_out.states[:16], held_out.actions[:16], held_out.concepts[:16]).mean
    np.testing.assert_array_equal(np.load(tmp_path / "mean.npy"), expected)
