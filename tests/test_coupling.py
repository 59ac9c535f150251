"""Coupling graphs and the vectorised diffusive coupling between characters (Osc1)."""

import numpy as np
import pytest
from scipy import sparse

from synergait.controllers import coupling as C
from synergait.controllers.crowd import random_states, run_sync


def _reference_coupling(K, x):
    """Explicit double loop: sum_j K_ij (x_j - x_i), the oracle for the matrix form."""
    out = np.zeros_like(x)
    for i in range(x.shape[0]):
        for j in range(x.shape[0]):
            out[i] += K[i, j] * (x[j] - x[i])
    return out


@pytest.mark.parametrize("name,n,degrees", [
    ("all-to-all", 5, [4, 4, 4, 4, 4]),
    ("chain", 5, [1, 2, 2, 2, 1]),
    ("ring", 5, [2, 2, 2, 2, 2]),
    ("star", 5, [4, 1, 1, 1, 1]),
])
def test_named_graphs_have_the_right_links(name, n, degrees):
    a = C.adjacency(name, n)
    assert a.shape == (n, n)
    assert np.array_equal(a, a.T)
    assert np.all(np.diag(a) == 0)
    assert a.sum(axis=1).tolist() == degrees


def test_graph_gains_scale_with_k_and_laplacian_rows_sum_to_zero():
    g = C.ring(6, 0.7)
    assert np.allclose(g.gains, 0.7 * C.adjacency("ring", 6))
    assert np.allclose(g.laplacian.sum(axis=1), 0.0)
    assert g.laplacian[0, 0] == pytest.approx(1.4)


def test_leader_group_is_unidirectional():
    g = C.leader_group(4, k=0.2, alpha=0.25)
    assert g.n == 5
    assert np.all(g.gains[0] == 0.0)  # the leader receives nothing
    assert np.allclose(g.gains[1:, 0], 0.25)  # every follower is pulled towards the leader
    assert np.allclose(g.gains[1:, 1:], 0.2 * C.adjacency("all-to-all", 4))
    assert g.leaders.tolist() == [0]
    assert C.leader_group(4, 0.01, 0.0).leaders.tolist() == [0]  # alpha = 0 keeps the role


def test_user_graph_from_weighted_matrix_and_leader_detection():
    m = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.3], [0.0, 0.3, 0.0]])
    g = C.from_adjacency(m)
    assert g.name == "user" and g.n == 3
    assert g.leaders.tolist() == [0]
    assert not g.symmetric


@pytest.mark.parametrize("matrix,message", [
    (np.zeros((2, 3)), r"square \(n, n\) matrix, got shape \(2, 3\)"),
    (np.array([[0.0, 1.0], [1.0, 2.0]]), r"diagonal entry \[1, 1\] = 2.0"),
    (np.array([[0.0, np.nan], [1.0, 0.0]]), r"entry \[0, 1\] is not finite"),
    (np.zeros((1, 1)), r"at least 2 characters"),
])
def test_bad_user_matrices_name_the_entry(matrix, message):
    with pytest.raises(C.CouplingError, match=r"gains\.csv: (need (a )?)?" + message):
        C.from_adjacency(matrix, source="gains.csv")


def test_bad_names_and_sizes():
    with pytest.raises(C.CouplingError, match=r"unknown graph 'tree'"):
        C.make_graph("tree", 4)
    with pytest.raises(C.CouplingError, match=r"ring: need an integer number of characters >= 3, got 2"):
        C.ring(2)
    with pytest.raises(C.CouplingError, match=r"gain must be finite"):
        C.chain(3, float("inf"))


def test_matrix_coupling_matches_the_loop_reference_dense_and_sparse():
    rng = np.random.default_rng(0)
    K = rng.normal(size=(7, 7))
    np.fill_diagonal(K, 0.0)  # directed, mixed signs
    x = rng.normal(size=(7, 2))
    ref = _reference_coupling(K, x)
    lap = C.laplacian(K)
    assert np.allclose(C.diffusive_coupling(lap, x), ref, atol=1e-12)
    assert np.allclose(C.diffusive_coupling(sparse.csr_matrix(lap), x), ref, atol=1e-12)
    # extra axes (independent runs) are carried along
    xb = rng.normal(size=(7, 4, 2))
    got = C.diffusive_coupling(lap, xb)
    for b in range(4):
        assert np.allclose(got[:, b], _reference_coupling(K, xb[:, b]), atol=1e-12)


def test_coupling_acts_on_osc1_only():
    rng = np.random.default_rng(1)
    state = rng.normal(size=(4, 3, 2))  # (n_chars, n_osc, 2)
    lap = C.all_to_all(4, 0.5).laplacian
    out = C.couple_osc1(lap, state)
    assert out.shape == state.shape
    assert np.all(out[:, 1:] == 0.0)
    assert np.allclose(out[:, 0], _reference_coupling(0.5 * C.adjacency("all-to-all", 4), state[:, 0]))
    with pytest.raises(C.CouplingError, match=r"does not match 5 characters"):
        C.diffusive_coupling(lap, rng.normal(size=(5, 2)))


def test_hopf_field_limit_cycle_and_dispersion():
    phi = np.linspace(0, 2 * np.pi, 9)[:-1]
    on_cycle = np.stack([np.cos(phi), np.sin(phi)], -1)
    v = C.hopf_rhs(on_cycle, 2.0)
    assert np.allclose(v, 2.0 * np.stack([-np.sin(phi), np.cos(phi)], -1))  # pure rotation at r = 1
    assert C.dispersion(np.zeros(5)) == pytest.approx(0.0)
    assert C.dispersion(phi) == pytest.approx(1.0)  # splay state: |sum| = 0


def test_run_sync_is_deterministic_given_the_seed():
    g = C.all_to_all(3, 0.5)
    a = run_sync(g, random_states(3, np.random.default_rng(7), batch=(2,)), 2.0)
    b = run_sync(g, random_states(3, np.random.default_rng(7), batch=(2,)), 2.0)
    assert np.array_equal(a.phases, b.phases)
    assert a.phases.shape == (len(a.times), 3, 2)


def test_uncoupled_oscillators_keep_their_phase_differences():
    x0 = random_states(3, np.random.default_rng(2))
    run = run_sync(C.all_to_all(3, 1.0), x0, 3.0, couple_from=10.0)  # coupling never switched on
    d0 = np.angle(np.exp(1j * (run.phases[0] - run.phases[0, 0])))
    d1 = np.angle(np.exp(1j * (run.phases[-1] - run.phases[-1, 0])))
    assert np.allclose(d0, d1, atol=1e-6)
