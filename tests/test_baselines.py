"""PCA / FastICA / NMF baselines: same matrix, same model interface, Q on the centred matrix."""

from __future__ import annotations

import numpy as np
import pytest

from synergait.learning import mocap
from synergait.learning.anechoic import model_quality, reconstruct
from synergait.learning.baselines import METHODS, fit_baseline, fit_ica, fit_nmf, fit_pca
from synergait.learning.compare import compare_data, format_table
from synergait.learning.datasets import build_matrix, quality
from synergait.learning.errors import ShapeError
from synergait.learning.synergy_model import SynergyModel


@pytest.fixture(scope="module")
def data():
    return build_matrix([mocap.shipped_clip(n) for n in ("walk", "turn_left0", "turn_right1", "punch")], 32)


def test_matrix_layout(data):
    assert data.values.shape == (4 * 28, 32)
    assert list(data.row_periodic) == [True] * 84 + [False] * 28
    np.testing.assert_allclose(data.centred.mean(axis=1), 0, atol=1e-12)
    walk = mocap.resample(mocap.shipped_clip("walk"), 32).angles.T
    np.testing.assert_array_equal(data.values[data.clip_rows(0)], walk)


def test_pca_is_the_truncated_svd_of_the_centred_matrix(data):
    X = data.centred
    s = np.linalg.svd(X, compute_uv=False)
    for J in (1, 3, 5):
        model = fit_pca(data, J)
        expect = 1 - np.sqrt(np.sum(s[J:] ** 2)) / np.linalg.norm(X)
        assert abs(model_quality(model, data)[0] - expect) < 1e-9
        assert model.sources.shape == (J, 32)  # time courses shared by all rows
        assert abs(model.info["q"] - expect) < 1e-9


def test_ica_spans_the_pca_subspace(data):
    for J in (2, 4):
        q_ica = model_quality(fit_ica(data, J), data)[0]
        q_pca = model_quality(fit_pca(data, J), data)[0]
        assert abs(q_ica - q_pca) < 1e-6


def test_nmf_is_non_negative_and_improves_with_sources(data):
    qs = []
    for J in (1, 3, 5):
        model = fit_nmf(data, J)
        assert np.all(model.sources >= 0)
        W = np.vstack([s.weights for s in model.styles.values()])
        assert np.all(W >= 0)
        qs.append(model_quality(model, data)[0])
    assert qs[0] < qs[1] < qs[2]
    assert qs[2] <= model_quality(fit_pca(data, 5), data)[0] + 1e-9  # PCA is optimal at a given J


@pytest.mark.parametrize("method", METHODS)
def test_same_interface_and_round_trip(data, method, tmp_path):
    model = fit_baseline(method, data, 3)
    assert model.method == method and model.n_sources == 3 and model.n_samples == 32
    assert list(model.styles) == list(data.clip_names)
    for style in model.styles.values():
        assert np.all(style.delays == 0)
    np.testing.assert_allclose(np.sqrt(np.mean(model.sources ** 2, axis=1)), 1.0)
    back = SynergyModel.load(model.save(tmp_path / f"{method}.npz"), expect_channels=mocap.CHANNELS)
    assert back.method == method
    O = np.vstack([reconstruct(back, n) for n in data.clip_names])
    q, ev = quality(data.centred, O - data.means[:, None])
    assert abs(q - model.info["q"]) < 1e-9 and abs(ev - model.info["explained_variance"]) < 1e-9


def test_unknown_method_and_bad_source_count(data):
    with pytest.raises(ShapeError, match=r"unknown baseline 'svd' \(known: pca, ica, nmf\)"):
        fit_baseline("svd", data, 2)
    with pytest.raises(ShapeError, match=r"n_sources must be in 1..32 for a 112 x 32 matrix, got 40"):
        fit_pca(data, 40)


def test_compare_table_is_like_for_like(data):
    table = compare_data(data, max_sources=2)
    assert list(table) == ["anechoic", "pca", "ica", "nmf"]
    for method, row in table.items():
        assert list(row) == ["1", "2"]
        assert row["1"] <= row["2"] + 1e-9
    assert table["anechoic"]["2"] > table["pca"]["2"]
    text = format_table({"clips": table})
    assert "[clips]" in text and "anechoic" in text and f"{table['pca']['2']:.4f}" in text
