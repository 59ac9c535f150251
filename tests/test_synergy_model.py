"""The synergy model artifact (.npz + JSON meta, no pickle): round trip and clear errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from synergait.learning import mocap
from synergait.learning.errors import ModelArtifactError
from synergait.learning.synergy_model import ARTIFACT_KIND, Style, SynergyModel


def _model(method="anechoic") -> SynergyModel:
    rng = np.random.default_rng(3)
    D, J, N = len(mocap.CHANNELS), 3, 16
    styles = {name: Style(name, rng.standard_normal(D), rng.standard_normal((D, J)), rng.uniform(-8, 8, (D, J)),
                          1.25, True) for name in ("walk", "turn_left0")}
    return SynergyModel(sources=rng.standard_normal((J, N)), source_periodic=np.array([True, True, False]),
                        channels=mocap.CHANNELS, styles=styles, method=method,
                        extras={"svr_alpha": rng.standard_normal((4, 5))}, info={"q": 0.93, "note": "test"})


@pytest.mark.parametrize("method", ["anechoic", "pca", "ica", "nmf"])
def test_round_trip_keeps_every_array_and_field(tmp_path, method):
    model = _model(method)
    path = model.save(tmp_path / "m.npz")
    back = SynergyModel.load(path, expect_channels=mocap.CHANNELS)
    assert back.method == method
    assert back.channels == model.channels
    np.testing.assert_array_equal(back.sources, model.sources)
    np.testing.assert_array_equal(back.source_periodic, model.source_periodic)
    assert list(back.styles) == list(model.styles)
    for name, s in model.styles.items():
        b = back.styles[name]
        np.testing.assert_array_equal(b.means, s.means)
        np.testing.assert_array_equal(b.weights, s.weights)
        np.testing.assert_array_equal(b.delays, s.delays)
        assert (b.period_s, b.periodic) == (s.period_s, s.periodic)
    np.testing.assert_array_equal(back.extras["svr_alpha"], model.extras["svr_alpha"])
    assert back.info == {"q": 0.93, "note": "test"}


def test_artifact_loads_without_pickle(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as z:
        assert "meta" in z.files and z["sources"].dtype == np.float64


def test_fitted_model_round_trip(tmp_path):
    from synergait.learning.anechoic import fit_clips, reconstruct

    clips = [mocap.shipped_clip("walk"), mocap.shipped_clip("turn_left0")]
    model = fit_clips(clips, 2, n_samples=32).model
    back = SynergyModel.load(model.save(tmp_path / "fit.npz"))
    np.testing.assert_array_equal(reconstruct(back, "walk"), reconstruct(model, "walk"))


def test_corrupt_file_is_a_clear_error(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    data = path.read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelArtifactError, match=r"truncated\.npz: not a readable \.npz model artifact"):
        SynergyModel.load(bad)
    text = tmp_path / "text.npz"
    text.write_text("not a model")
    with pytest.raises(ModelArtifactError, match=r"text\.npz: not a readable"):
        SynergyModel.load(text)


def test_missing_file(tmp_path):
    with pytest.raises(ModelArtifactError, match=r"nope\.npz: no such model file"):
        SynergyModel.load(tmp_path / "nope.npz")


def _rewrite_meta(src, dst, change):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    change(meta)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(dst, **arrays)
    return dst


def test_wrong_kind_is_rejected(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    bad = _rewrite_meta(path, tmp_path / "other.npz", lambda m: m.update(kind="someone.else"))
    with pytest.raises(ModelArtifactError, match=rf"other\.npz: artifact kind 'someone\.else', expected '{ARTIFACT_KIND}'"):
        SynergyModel.load(bad)


def test_wrong_version_is_rejected(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    bad = _rewrite_meta(path, tmp_path / "v9.npz", lambda m: m.update(version=9))
    with pytest.raises(ModelArtifactError, match=r"v9\.npz: artifact version 9"):
        SynergyModel.load(bad)


def test_npz_without_meta_is_rejected(tmp_path):
    bad = tmp_path / "plain.npz"
    np.savez(bad, sources=np.zeros((2, 4)))
    with pytest.raises(ModelArtifactError, match=r"plain\.npz: no 'meta' entry"):
        SynergyModel.load(bad)


def test_missing_array_is_named(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "style1_delays"}
    np.savez(tmp_path / "cut.npz", **arrays)
    with pytest.raises(ModelArtifactError, match=r"cut\.npz: missing entry 'style1_delays'"):
        SynergyModel.load(tmp_path / "cut.npz")


def test_channel_mismatch_is_rejected(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    other = tuple(c for c in mocap.CHANNELS if not c.startswith("neck"))
    with pytest.raises(ModelArtifactError, match=r"m\.npz: model channels .* \(28\) do not match the expected .* \(25\)"):
        SynergyModel.load(path, expect_channels=other)


def test_shape_mismatch_inside_artifact_names_the_style(tmp_path):
    model = _model()
    walk = model.styles["walk"]
    broken = SynergyModel(model.sources, model.source_periodic, model.channels,
                          {"walk": Style("walk", walk.means, walk.weights[:, :2], walk.delays, 1.0)})
    with pytest.raises(ModelArtifactError, match=r"style 'walk': weights has shape \(28, 2\), expected \(28, 3\)"):
        broken.save(tmp_path / "b.npz")


def test_saved_file_is_a_zip_of_npy_entries(tmp_path):
    path = _model().save(tmp_path / "m.npz")
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    assert {"sources.npy", "source_periodic.npy", "meta.npy", "style0_means.npy", "extra_svr_alpha.npy"} <= names


def test_shipped_model_is_canonical_within_the_allowed_quality_drop():
    """Issue 11: the shipped artifact's styles are canonical and its Q is at most 0.005 below the raw
    fit's (recorded by the learner in the artifact: 0.8839 against 0.8889)."""
    from synergait.paths import DATA_DIR

    info = SynergyModel.load(DATA_DIR / "synergy_model.npz").info
    assert info["canonical_styles"] is True and info["raw_pair_margin"] == 0.01
    assert 0.0 < info["q_before_canonical"] - info["q"] <= 0.005
    assert info["q"] == pytest.approx(0.8839, abs=5e-5)
