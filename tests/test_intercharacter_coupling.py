"""Inter-character coupling inside the SynergyCPG (SEED-DIGEST sec. 8): Osc1 diffusive coupling
through a graph, its contraction check, the external drive, distance-frequency following,
step-size amplitude, the kinematic turn about the contact point, determinism."""

import warnings

import numpy as np
import pytest

from synergait.controllers import coupling as cpl
from synergait.controllers.contraction import ContractionWarning
from synergait.controllers.cpg import CPGError, SynergyCPG
from synergait.controllers.kinematic import SOLE_POINTS, KinematicCharacters
from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, synthetic_model

DT = 1 / 60


@pytest.fixture(scope="module")
def model():
    m = synthetic_model(7)
    return attach_maps(m, fit_primitive_maps(m))


def _spread(phase):
    return np.abs(np.angle(np.exp(1j * (phase - phase[0])))).max()


def _walk(model, graph, seconds, phase0=(0.0, 2.0, 4.0), seed=None):
    cpg = SynergyCPG(model, None, len(phase0), DT, phase0=list(phase0))
    cert = cpg.set_coupling(graph) if graph is not None else None
    kc = KinematicCharacters(len(phase0), np.array([[0.0, 0.0], [0.0, 1.5], [0.0, -1.5]])[:len(phase0)])
    rng = np.random.default_rng(seed) if seed is not None else None
    roots = []
    for t in range(int(seconds / DT)):
        if rng is not None and t < 30:
            v = np.zeros((cpg.n_chars, cpg.n_osc))
            v[:, 0] = rng.normal(scale=5.0, size=cpg.n_chars)
            cpg.set_noise(v)
        elif rng is not None:
            cpg.set_noise(0.0)
        kc.update(cpg.step())
        roots.append(kc.root_pos.copy())
    return cpg, cert, np.array(roots)


def test_three_kinematic_characters_synchronise_above_the_bound_and_not_uncoupled(model):
    k = 1.0
    c = SynergyCPG(model, None, 3, DT).osc1_jacobian_bound().value
    assert k * 3 > c  # all-to-all: lambda_L+ = N
    coupled, cert, roots = _walk(model, cpl.all_to_all(3, k), 20.0)
    assert cert.contracting and cert.margin == pytest.approx(3 * k - c)
    free, _, _ = _walk(model, None, 20.0)
    assert _spread(coupled.phase) < 0.05  # [rad] Osc1 phase differences -> 0
    assert _spread(free.phase) > 1.5  # uncoupled: the initial differences (2 rad) stay
    assert np.all(np.isfinite(roots))  # the kinematic characters were propagated all along


def test_violated_certificate_warns_and_names_the_graph(model):
    cpg = SynergyCPG(model, None, 3, DT)
    with pytest.warns(ContractionWarning, match=r"my crowd: all-to-all graph of 3 characters \(k=0.05\) violates"):
        cert = cpg.set_coupling(cpl.all_to_all(3, 0.05), context="my crowd")
    assert cert.violated
    with pytest.raises(CPGError, match="coupling graph 'ring' has 4 characters, the CPG has 3"):
        cpg.set_coupling(cpl.ring(4, 1.0))


def test_osc1_bound_is_at_least_the_origin_value_and_grows_with_the_region(model):
    cpg = SynergyCPG(model, None, 1, DT)
    zeta_a = float(cpg.maps.zeta(cpg.w0[0]) * cpg.maps.a)  # lambda_max of the symmetric Jacobian at z = 0
    b1, b2 = cpg.osc1_jacobian_bound(1.0), cpg.osc1_jacobian_bound(1.5)
    assert b1.value >= zeta_a - 1e-9 and b2.value > b1.value
    assert np.abs(b2.argmax).max() <= 1.5 + 1e-12  # the supremum is taken inside the bounded region


def test_leader_is_not_pulled_and_follower_locks_on(model):
    gains = np.array([[0.0, 0.0], [2.0, 0.0]])  # 1 follows 0
    led = SynergyCPG(model, None, 2, DT, phase0=[0.0, 3.0])
    led.set_coupling(gains)
    alone = SynergyCPG(model, None, 1, DT, phase0=[0.0])
    for _ in range(int(15 / DT)):
        led.step()
        alone.step()
    assert np.array_equal(led.state[0], alone.state[0])  # unidirectional: bitwise unaffected
    assert _spread(led.phase) < 0.05


def test_drive_locks_osc1_to_the_music_phase(model):
    cpg = SynergyCPG(model, None, 3, DT, phase0=[0.5, 2.5, 4.5])
    w = float(cpg.w0[0])
    cpg.set_drive(lambda t: w * t + 1.0, 2.0)
    for _ in range(int(15 / DT)):
        cpg.step()
    err = np.angle(np.exp(1j * (cpg.phase - (w * cpg.t + 1.0))))
    assert np.abs(err).max() < 0.05


def test_distance_frequency_following_and_step_size(model):
    cpg = SynergyCPG(model, None, 3, DT)
    base = cpg.w0.copy()
    off = cpg.set_following([1.0, -0.5, 10.0], 0.8)
    assert off == pytest.approx([0.8, -0.4, 0.3 * base[2]])  # eq. 2.36, clipped to 30 %
    assert cpg.w0 == pytest.approx(base + off)
    off = cpg.set_following_sigmoid([0.0, -50.0, 50.0], gamma=2.0, slow=0.8, fast=1.2)
    assert off == pytest.approx([0.0, -0.2 * base[1], 0.2 * base[2]])  # eq. 5.6: eta = 1/2, 0, 1
    ref = SynergyCPG(model, None, 3, DT)
    ref.set_omega_offset(cpg.omega_offset)
    cpg.set_amplitude([1.0, 0.0, 2.0])
    x, xr = cpg.step(), ref.step()
    assert np.array_equal(cpg.state, ref.state)  # the step size does not touch the oscillators
    assert np.allclose(x[1], cpg.m[1])  # amplitude 0: the mean posture
    assert np.allclose(x[2] - cpg.m[2], 2.0 * (xr[2] - ref.m[2]))  # twice the movement about the means
    with pytest.raises(CPGError, match="amplitude factor must be >= 0"):
        cpg.set_amplitude(-1.0)


def test_turn_is_applied_about_the_contact_point(model):
    cpg = SynergyCPG(model, None, 1, DT)
    kc = KinematicCharacters(1)
    kc.update(cpg.step())
    for _ in range(20):
        c = kc.contact[0]
        before = kc.points[0, SOLE_POINTS[c], :2].copy()
        kc.update(cpg.step(), turn=0.05)
        assert np.abs(kc.points[0, SOLE_POINTS[c], :2] - before).max() < 1e-12
    plain = KinematicCharacters(1)
    cpg2 = SynergyCPG(model, None, 1, DT)
    plain.update(cpg2.step())
    for _ in range(20):
        plain.update(cpg2.step())
    assert kc.yaw[0] - plain.yaw[0] == pytest.approx(20 * 0.05)


def test_coupled_run_is_deterministic(model):
    g = cpl.all_to_all(3, 1.0)
    a, _, ra = _walk(model, g, 3.0, seed=4)
    b, _, rb = _walk(model, g, 3.0, seed=4)
    c, _, rc = _walk(model, g, 3.0, seed=5)
    assert np.array_equal(a.state, b.state) and np.array_equal(ra, rb)
    assert not np.array_equal(ra, rc)
