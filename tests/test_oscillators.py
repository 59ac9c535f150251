"""Dynamic primitives: limit cycles against theory, the point attractor's bell-shaped velocity."""

import numpy as np
import pytest

from synergait.learning import oscillators as osc


def _settled_vdp(zeta, a, w0, dt, n_settle, n_run, start=None):
    f = lambda s: osc.vdp_field(s, zeta, a, w0)  # noqa: E731
    s = np.array([[[1.5 * np.sqrt(a), 0.0]]]) if start is None else np.array(start, float).reshape(1, 1, 2)
    for _ in range(n_settle):
        s = osc.rk4_step(f, s, dt)
    return osc.simulate(f, s, dt, n_run)[:, 0, 0]  # (T, 2)


def _period_from_maxima(traj, dt):
    yd = traj[:, 1]
    idx = np.flatnonzero((yd[:-1] > 0) & (yd[1:] <= 0))
    t = idx + yd[idx] / (yd[idx] - yd[idx + 1])
    return float(np.mean(np.diff(t)) * dt)


@pytest.mark.parametrize("a", [1.0, 2.25])
def test_van_der_pol_small_zeta_amplitude_and_period(a):
    w0 = 2 * np.pi / 1.25
    zeta = 0.05 * w0 / a  # eps = zeta a / w0 = 0.05
    dt = 1.25 / 200
    traj = _settled_vdp(zeta, a, w0, dt, n_settle=200 * 60, n_run=200 * 3)
    amp = np.abs(traj[:, 0]).max()
    assert amp == pytest.approx(2 * np.sqrt(a), rel=2e-3)
    assert np.abs(traj[:, 1]).max() == pytest.approx(2 * np.sqrt(a) * w0, rel=5e-3)
    T = _period_from_maxima(traj, dt)
    assert T == pytest.approx(2 * np.pi / w0, rel=1e-3)
    # second-order theory: T = (2 pi / w0)(1 + eps^2 / 16)
    assert T == pytest.approx(2 * np.pi / w0 * (1 + 0.05 ** 2 / 16), rel=2e-4)


def test_vdp_limit_cycle_helper_matches_rk4():
    w0, a, zeta = 5.0, 1.0, 0.25
    cycle, T = osc.vdp_limit_cycle(zeta, a, w0, 64)
    assert cycle.shape == (64, 2)
    assert cycle[0, 1] == pytest.approx(0.0, abs=1e-8)  # sample 0 is the maximum of y
    assert cycle[0, 0] == pytest.approx(np.abs(cycle[:, 0]).max(), abs=1e-4)
    traj = _settled_vdp(zeta, a, w0, T / 256, 0, 256 * 3, start=cycle[0])  # start on the cycle
    assert _period_from_maxima(traj, T / 256) == pytest.approx(T, rel=1e-6)
    assert np.abs(traj[256] - cycle[0]).max() < 1e-6  # back after one period
    assert np.abs(traj[256 // 64 * 10] - cycle[10]).max() < 1e-6
    assert osc.vdp_period(zeta, a, w0) == pytest.approx(T, rel=1e-8)


def test_hopf_radius_and_period():
    a, w, zeta = 2.0, 4.0, 2.0
    f = lambda s: osc.hopf_field(s, zeta, a, w)  # noqa: E731
    s0 = np.array([[[0.1, 0.0], [3.0, 0.0]]])  # inside and outside the cycle
    dt = 2 * np.pi / w / 500
    traj = osc.simulate(f, s0, dt, 500 * 12)[:, 0]  # (T, 2 osc, 2)
    r = np.linalg.norm(traj[-500:], axis=-1)
    assert np.abs(r - np.sqrt(a)).max() < 1e-6
    ang = np.unwrap(np.arctan2(traj[-501:, 0, 1], traj[-501:, 0, 0]))
    assert (ang[-1] - ang[0]) == pytest.approx(2 * np.pi, rel=1e-6)  # one turn per 2 pi / w, ccw


def test_velocity_coupling_synchronises_and_no_coupling_does_not():
    w0, a = 5.0, 1.0
    zeta = 0.05 * w0 / a
    s = np.zeros((2, 3, 2))
    ph = np.array([0.0, 1.0, -1.5])
    s[:, :, 0] = 2 * np.cos(ph)
    s[:, :, 1] = -2 * w0 * np.sin(ph)
    k = np.array([[1.0], [0.0]])  # character 0 coupled, character 1 not
    f = lambda x: osc.vdp_field(x, zeta, a, w0, k=k)  # noqa: E731
    dt = 0.01
    for _ in range(1000):
        s = osc.rk4_step(f, s, dt)
    phase = np.arctan2(-s[..., 1] / w0, s[..., 0])
    d = np.abs(np.angle(np.exp(1j * (phase - phase[:, :1]))))
    assert d[0].max() < 1e-3
    assert d[1].max() > 0.9


def test_point_attractor_matches_tanh_and_bell_shaped_velocity():
    u, t0 = 4.0, 1.0
    dt = 1e-3
    t = np.arange(0, 2001) * dt
    y0, _ = osc.point_attractor_solution(t[:1], u, t0)
    f = lambda y: osc.point_attractor_field(y, u)  # noqa: E731
    ys = osc.simulate(f, y0, dt, 2000)[:, 0]
    y_ref, v_ref = osc.point_attractor_solution(t, u, t0)
    assert np.abs(ys - y_ref).max() < 1e-10
    v = osc.point_attractor_field(ys, u)
    assert np.abs(v - v_ref).max() < 1e-9
    # bell shape: single peak u/4 at t0 (y = 1/2), symmetric, monotone on both sides
    k = int(np.argmax(v))
    assert t[k] == pytest.approx(t0, abs=dt)
    assert v[k] == pytest.approx(u / 4, rel=1e-6)
    assert np.all(np.diff(v[:k + 1]) > 0) and np.all(np.diff(v[k:]) < 0)
    assert np.abs(v[k - 500] - v[k + 500]) < 1e-9
    # u < 0: the same movement backwards
    y_back, v_back = osc.point_attractor_solution(t, -u, t0)
    assert np.allclose(y_back, 1 - y_ref) and np.allclose(v_back, -v_ref)


def test_phase_of_runs_counter_clockwise():
    z = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    assert np.allclose(osc.phase_of(z), [0, np.pi / 2, np.pi, 3 * np.pi / 2])
