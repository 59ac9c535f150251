"""Phase-plane maps: numpy SVR == scikit-learn, the polar table == the SVR, behaviour off the
attractor, artifact round trip."""

import numpy as np
import pytest
from sklearn.svm import SVR

from synergait.controllers.maps import LineTable, PolarTable, svr_predict
from synergait.learning.oscillators import vdp_limit_cycle
from synergait.learning.errors import ModelArtifactError
from synergait.learning.primitive_maps import (SVRMap, attach_maps, fit_primitive_maps, maps_from_extras,
                                               one_shot_trajectory, periodic_training_set, synthetic_model)
from synergait.learning.synergy_model import SynergyModel


@pytest.fixture(scope="module")
def fitted():
    model = synthetic_model(3)
    return model, fit_primitive_maps(model)


def _cycle(maps, n):
    cyc, _ = vdp_limit_cycle(maps.zeta(maps.w0_ref), maps.a, maps.w0_ref, n)
    return cyc * maps.sigma


def test_numpy_svr_equals_sklearn_predict():
    rng = np.random.default_rng(0)
    th = np.arange(48) * 2 * np.pi / 48
    z = np.stack([np.cos(th), np.sin(th)], 1)
    s = np.cos(th) + 0.4 * np.sin(3 * th)
    X, y = periodic_training_set(z, s, (0.5, 1.0, 1.5))
    for gamma in (2.0, "scale"):
        svr = SVR(kernel="rbf", gamma=gamma, C=10.0, epsilon=0.02).fit(X, y)
        m = SVRMap.from_sklearn(svr)
        Q = rng.uniform(-2.5, 2.5, (4000, 2))  # inside and outside the cycle
        assert np.abs(svr_predict(m, Q) - svr.predict(Q)).max() < 1e-9
        assert svr_predict(m, Q.reshape(40, 100, 2)).shape == (40, 100)
    x1 = np.linspace(0, 1, 30)[:, None]
    svr1 = SVR(kernel="rbf", gamma=30.0, C=10.0, epsilon=0.01).fit(x1, np.sin(3 * x1[:, 0]))
    q1 = rng.uniform(-0.2, 1.2, (500, 1))
    assert np.abs(svr_predict(SVRMap.from_sklearn(svr1), q1) - svr1.predict(q1)).max() < 1e-9


def test_periodic_maps_reproduce_sources_on_the_cycle(fitted):
    model, maps = fitted
    z = _cycle(maps, model.n_samples)
    assert np.abs(np.linalg.norm(z, axis=1) - 1).max() < 0.02  # Sigma makes the cycle (nearly) circular
    for j, m in zip(maps.periodic_index, maps.periodic):
        err = svr_predict(m, z) - model.sources[j]
        assert np.sqrt(np.mean(err ** 2)) < 0.03  # unit-RMS sources
        assert m.n_support < 200


def test_polar_table_is_faithful_to_the_svr(fitted):
    _, maps = fitted
    tab = PolarTable.from_maps(maps.periodic)
    rng = np.random.default_rng(1)
    r = rng.uniform(0, tab.r_max, 3000)
    th = rng.uniform(-8, 8, 3000)  # any real angle
    pts = np.stack([r * np.cos(th), r * np.sin(th)], 1)
    for j, m in enumerate(maps.periodic):
        ref = svr_predict(m, pts)
        got = tab.lookup(np.full(3000, j), r, th)
        assert np.abs(got - ref)[r <= 1.5].max() < 1e-3  # the operating band (unit-RMS sources)
        assert np.abs(got - ref).max() < 2e-3
    one = LineTable.from_map(maps.one_shot)
    y = rng.uniform(0, 1, 2000)
    assert np.abs(one.lookup(y) - svr_predict(maps.one_shot, y[:, None])).max() < 1e-4


def test_map_is_sensible_off_the_attractor(fitted):
    """radial="scaled": f(r z) ~ r s(theta) inside the trained band 0.5..1.5, -> 0 at the origin
    (mean posture), monotone in r along rays (r >= 0.1), bounded and smooth outside the band."""
    model, maps = fitted
    z = _cycle(maps, model.n_samples)
    radii = np.linspace(0.0, 3.0, 61)
    for j, m in zip(maps.periodic_index, maps.periodic):
        s = model.sources[j]
        f = np.stack([svr_predict(m, r * z) for r in radii])  # (61, N)
        band = (radii >= 0.5) & (radii <= 1.5)
        assert np.abs(f[band] - radii[band, None] * s[None]).max() < 0.12 * np.abs(s).max()
        assert np.abs(f[0]).max() < 0.08 * np.abs(s).max()  # at rest: the mean posture
        inner = (radii >= 0.1) & (radii <= 1.5)
        assert np.abs(f[radii < 0.1]).max() < 0.08 * np.abs(s).max()  # a small, flat ball around the origin
        big = np.abs(s) > 0.3 * np.abs(s).max()
        df = np.diff(f[inner][:, big] * np.sign(s[big]), axis=0)
        assert df.min() > -1e-3 * np.abs(s).max()  # |f| grows with the radius along each ray
        assert np.abs(f).max() < 2.0 * np.abs(s).max()  # bounded, also at r = 3
        # smooth: radial slope bounded everywhere
        assert np.abs(np.diff(f, axis=0)).max() / (radii[1] - radii[0]) < 3.0 * np.abs(s).max()


def test_held_mode_keeps_the_source_value_off_the_attractor():
    model = synthetic_model(4, one_shot=False)
    maps = fit_primitive_maps(model, radial="held")
    z = _cycle(maps, model.n_samples)
    for j, m in zip(maps.periodic_index, maps.periodic):
        for r in (0.6, 1.0, 1.4):
            assert np.abs(svr_predict(m, r * z) - model.sources[j]).max() < 0.15 * np.abs(model.sources[j]).max()


def test_one_shot_map_follows_the_point_attractor(fitted):
    model, maps = fitted
    j = maps.one_shot_index
    N = model.n_samples
    times = np.arange(N) * maps.window_s / (N - 1)
    y = one_shot_trajectory(maps.u_abs, maps.pulse_amp, maps.pulse_s, times)
    assert np.all(np.diff(y) > 0)  # monotone over the window: f(y) is well defined
    assert y[-1] == pytest.approx(0.98, abs=0.01)
    err = svr_predict(maps.one_shot, y[:, None]) - model.sources[j]
    assert np.abs(err).max() < 0.05


def test_maps_round_trip_through_the_artifact(fitted, tmp_path):
    model, maps = fitted
    path = attach_maps(model, maps).save(tmp_path / "m.npz")
    back = maps_from_extras(SynergyModel.load(path).extras)
    assert back.eps == maps.eps and back.w0_ref == maps.w0_ref and back.radial == maps.radial
    assert np.array_equal(back.periodic_index, maps.periodic_index)
    for a, b in zip(back.periodic + (back.one_shot,), maps.periodic + (maps.one_shot,)):
        assert np.array_equal(a.support, b.support) and np.array_equal(a.dual, b.dual)
        assert a.gamma == b.gamma and a.intercept == b.intercept
    with np.load(path, allow_pickle=False) as zf:
        assert "extra_cpg_params" in zf.files


def test_missing_maps_are_reported(fitted):
    model, _ = fitted
    with pytest.raises(ModelArtifactError, match="no fitted CPG maps.*cpg_params"):
        maps_from_extras(model.extras, "walk.npz")
