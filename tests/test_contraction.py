"""Contraction certificates, the Hopf Jacobian bound, and the thesis' examples of ch. 6.1."""

import json
import warnings

import numpy as np
import pytest

from synergait import cli
from synergait.controllers import contraction as X
from synergait.controllers import coupling as C
from synergait.controllers import navigation as nav
from synergait.controllers.crowd import max_phase_spread, random_states, run_sync

OMEGA = 2.0 * np.pi  # one gait cycle per second


# ---------------------------------------------------------------------------------------------
# closed forms


@pytest.mark.parametrize("name,ns", [("all-to-all", range(2, 13)), ("chain", range(2, 13)),
                                     ("ring", range(3, 13)), ("star", range(3, 13))])
def test_numerical_lambda_plus_matches_closed_forms(name, ns):
    for n in ns:
        cert = X.certify(C.make_graph(name, n, 1.0))
        assert cert.lambda_plus == pytest.approx(X.closed_form_lambda_plus(name, n), abs=1e-9), (name, n)
        assert cert.coupling_bound == pytest.approx(X.closed_form_lambda_plus(name, n), abs=1e-9)
        assert cert.connected


def test_closed_form_values_spelled_out():
    assert X.certify(C.all_to_all(7)).lambda_plus == pytest.approx(7.0)
    assert X.certify(C.chain(6)).lambda_plus == pytest.approx(2 * (1 - np.cos(np.pi / 6)))
    assert X.certify(C.ring(6)).lambda_plus == pytest.approx(2 * (1 - np.cos(2 * np.pi / 6)))
    assert X.certify(C.star(6)).lambda_plus == pytest.approx(1.0)


def test_gain_enters_linearly_and_min_rate_is_k_lambda_minus_one():
    cert = X.certify(C.chain(5, 4.0))
    lam = 2 * (1 - np.cos(np.pi / 5))
    assert cert.coupling_bound == pytest.approx(4.0 * lam)
    assert cert.min_rate == pytest.approx(4.0 * lam - 1.0, abs=1e-9)
    assert cert.contracting is True
    assert cert.scale_needed == pytest.approx(1.0 / (4.0 * lam))


@pytest.mark.parametrize("nf", [2, 3, 4, 6, 8])
def test_leader_bound_is_k_n_plus_alpha(nf):
    rng = np.random.default_rng(nf)
    k, alpha = rng.uniform(0.01, 0.5), rng.uniform(0.0, 1.5)
    cert = X.certify(C.leader_group(nf, k, alpha))
    assert cert.coupling_bound == pytest.approx(k * nf + alpha, abs=1e-9)
    assert X.closed_form_bound(C.leader_group(nf, k, alpha)) == pytest.approx(k * nf + alpha)
    # onto the leader itself: lambda_min(k L_G + alpha I) = alpha (L_G 1 = 0)
    assert cert.leader_bound == pytest.approx(alpha, abs=1e-9)


def test_leader_with_a_chain_group():
    cert = X.certify(C.leader_group(5, 0.3, 0.4, group="chain"))
    assert cert.coupling_bound == pytest.approx(0.3 * 2 * (1 - np.cos(np.pi / 5)) + 0.4, abs=1e-9)


def test_thesis_leader_numbers():
    assert X.certify(C.leader_group(4, 0.2, 0.25)).contracting  # 0.8 + 0.25 > 1 (fig. 6.9)
    assert X.certify(C.leader_group(4, 0.01, 1.0)).contracting  # 0.04 + 1 > 1 (ex. 7)
    assert X.certify(C.leader_group(4, 0.01, 0.0)).violated  # ex. 6
    assert X.k_threshold("leader", 4, alpha=0.0) == pytest.approx(0.25)  # "k > 1/4" for the group alone


def test_directed_and_disconnected_graphs():
    k = 2.0
    n = 6
    a = np.zeros((n, n))
    a[np.arange(n), (np.arange(n) + 1) % n] = k  # one-way ring
    cert = X.certify(C.from_adjacency(a))
    assert cert.coupling_bound == pytest.approx(0.5 * k * 2 * (1 - np.cos(2 * np.pi / n)), abs=1e-9)
    assert "directed" in cert.note
    two = np.zeros((4, 4))
    two[0, 1] = two[1, 0] = two[2, 3] = two[3, 2] = 5.0  # two separate pairs
    cert = X.certify(C.from_adjacency(two))
    assert not cert.connected and not cert.contracting
    assert cert.coupling_bound == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# the oscillator bound, computed


def test_hopf_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    x = rng.uniform(-2.0, 2.0, size=(200, 2))
    for zeta, a, w in [(1.0, 1.0, OMEGA), (2.0, 0.5, 3.0), (0.7, 1.3, -1.0)]:
        fd = X.fd_jacobian(lambda s: C.hopf_rhs(s, w, zeta, a), x)
        assert np.max(np.abs(fd - X.hopf_jacobian(x, w, zeta, a))) < 1e-6


def test_hopf_symmetric_bound_is_one_in_thesis_normalisation():
    b = X.hopf_symmetric_bound()
    assert b.value == pytest.approx(1.0, abs=1e-9)
    assert np.hypot(*b.argmax) < 1e-3  # attained at the origin
    fd = X.hopf_symmetric_bound(use_fd=True)  # Jacobians by finite differences of the field
    assert fd.value == pytest.approx(1.0, abs=1e-6)


def test_bound_is_an_upper_bound_of_sampled_states_and_tracks_parameters():
    rng = np.random.default_rng(1)
    x = rng.normal(scale=1.5, size=(5000, 2))
    fd = X.fd_jacobian(lambda s: C.hopf_rhs(s, OMEGA), x)
    assert X.sym_lambda_max(fd).max() <= X.hopf_symmetric_bound().value + 1e-6
    assert X.hopf_symmetric_bound(zeta=1.5, a=2.0).value == pytest.approx(3.0, abs=1e-9)  # zeta * a
    assert X.hopf_symmetric_bound(zeta=2.0, a=0.5, omega=9.0).value == pytest.approx(1.0, abs=1e-9)


def test_certificate_uses_a_given_oscillator_bound():
    assert X.certify(C.all_to_all(3, 0.5), jacobian_bound=2.0).violated  # 1.5 < 2
    assert X.certify(C.all_to_all(3, 0.5)).contracting  # 1.5 > 1


# ---------------------------------------------------------------------------------------------
# warnings before a scenario runs


def test_violating_scenario_warns_before_running():
    with pytest.warns(X.ContractionWarning, match=r"all-to-all graph of 3 characters \(k=0.111\) violates"):
        run_sync(C.all_to_all(3, 0.111), random_states(3, np.random.default_rng(0)), 0.1)
    with pytest.warns(X.ContractionWarning, match=r"leader graph of 5 characters \(k=0.01, alpha=0\)"):
        X.check(C.leader_group(4, 0.01, 0.0))


def test_certified_and_marginal_scenarios_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run_sync(C.all_to_all(3, 0.334), random_states(3, np.random.default_rng(0)), 0.1)
        cert = X.check(C.chain(3, 1.0))  # k lambda_L+ = 1 exactly: the thesis' "k >= 1"
    assert not cert.contracting and not cert.violated
    assert cert.min_rate == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# the thesis' examples (ch. 6.1), 8 seeded random initial conditions each, time in gait cycles


def _spread(run, t):
    """Largest phase spread over the runs at time t [rad]."""
    return float(max_phase_spread(run.phases[np.searchsorted(run.times, t)], axis=0).max())


def _x0(n, seed=3):
    return random_states(n, np.random.default_rng(seed), batch=(8,))


def test_all_to_all_three_characters():
    quiet = warnings.catch_warnings()
    with quiet:
        warnings.simplefilter("ignore", X.ContractionWarning)
        fast = run_sync(C.all_to_all(3, 0.334), _x0(3), 40.0, omega=OMEGA)
        slow = run_sync(C.all_to_all(3, 0.111), _x0(3), 40.0, omega=OMEGA)
        none = run_sync(C.all_to_all(3, -2.0), _x0(3), 40.0, omega=OMEGA)
    assert _spread(fast, 10.0) < 0.01  # synchronised within 10 cycles
    assert _spread(slow, 10.0) > 0.1  # ... k = 0.111 is not yet
    assert _spread(slow, 40.0) < 0.01  # ... but gets there "very slowly" (bounds are sufficient only)
    assert _spread(none, 40.0) > 2.0  # k = -2: no coordination at all
    assert none.radii[-1].mean() == pytest.approx(np.sqrt(7.0), rel=0.05)  # limit cycle distorted (r^2 = 1 + 6)
    assert fast.radii[-1].mean() == pytest.approx(1.0, abs=1e-3)


def test_chain_three_characters():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", X.ContractionWarning)
        sync = run_sync(C.chain(3, 1.0), _x0(3), 10.0, omega=OMEGA)
        weak = run_sync(C.chain(3, 0.333), _x0(3), 10.0, omega=OMEGA)
    assert _spread(sync, 10.0) < 0.01
    assert _spread(weak, 10.0) > 0.1  # not within the run


def _lag_to_leader(run, t):
    i = np.searchsorted(run.times, t)
    return float(np.abs(nav.wrap(run.phases[i, 1:] - run.phases[i, :1])).max())


def test_leader_and_four_followers():
    x0 = _x0(5, seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", X.ContractionWarning)
        none = run_sync(C.leader_group(4, 0.01, 0.0), x0, 20.0, omega=OMEGA)
    sync = run_sync(C.leader_group(4, 0.01, 1.0), x0, 20.0, omega=OMEGA)
    assert _lag_to_leader(none, 20.0) > 1.0  # k = 0.01, alpha = 0: no coordination
    assert _lag_to_leader(sync, 10.0) < 0.01  # alpha = 1: synchronised with the leader


@pytest.mark.parametrize("who", [0, 2])  # 0: the leader, 2: a follower
def test_leader_group_resyncs_after_a_frequency_perturbation(who):
    x0 = _x0(5, seed=5)

    def omega(t):
        w = np.full((5, 1), OMEGA)
        if 20.0 <= t < 21.0:
            w[who] = 1.25 * OMEGA  # a quarter cycle of phase shift
        return w

    run = run_sync(C.leader_group(4, 0.2, 0.25), x0, 45.0, omega_fn=omega, couple_from=2.0)
    assert _lag_to_leader(run, 1.9) > 1.0  # uncoupled start: random phases
    assert _lag_to_leader(run, 19.9) < 0.05  # coupled: synchronised
    assert _lag_to_leader(run, 21.0) > 0.5  # the perturbation is visible
    assert _lag_to_leader(run, 45.0) < 0.02  # and relaxes back to synchrony


# ---------------------------------------------------------------------------------------------
# the command and the convergence benchmark


def test_contraction_command_json(capsys):
    assert cli.main(["contraction", "--graph", "ring", "--n", "6", "--k", "1.5", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["lambda_plus"] == pytest.approx(1.0)
    assert d["contracting"] is True
    assert d["min_rate"] == pytest.approx(0.5)
    assert d["k_threshold"] == pytest.approx(1.0)


def test_contraction_command_leader_text_and_errors(capsys):
    assert cli.main(["contraction", "--graph", "leader", "--n", "4", "--k", "0.2", "--alpha", "0.25"]) == 0
    out = capsys.readouterr().out
    assert "4 followers" in out and "CONTRACTING" in out and "1.05" in out
    assert cli.main(["contraction", "--graph", "ring", "--n", "2"]) == 1
    assert "need an integer number of characters >= 3, got 2" in capsys.readouterr().err


def test_contraction_command_user_matrix(tmp_path, capsys):
    f = tmp_path / "gains.csv"
    f.write_text("0,1,0\n1,0,1\n0,1,0\n")
    assert cli.main(["contraction", "--adjacency", str(f), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["lambda_plus"] == pytest.approx(1.0)  # a 3-chain
    f.write_text("0,1\n1,3\n")
    assert cli.main(["contraction", "--adjacency", str(f)]) == 1
    assert "diagonal entry [1, 1]" in capsys.readouterr().err


def test_measured_slopes_follow_theory_for_every_graph_at_the_reported_precision():
    from synergait.benchmarks import convergence

    r = convergence.measure(graphs=convergence.GRAPHS, ns=range(3, 7), k_factors=(1.5, 3.0), runs=12, seed=1,
                            dt=0.01, t_end=12.0)
    for g in convergence.GRAPHS:  # all-to-all, chain, ring and star
        for n in range(3, 7):
            v = r["slopes"][g][str(n)]
            assert abs(v["measured"] - v["theory"]) <= 0.017 * v["theory"], (g, n, v)  # README: within 1.7 %
    assert r["trends"]["all-to-all"]["measured"] == "rising"
    assert r["trends"]["chain"]["measured"] == "falling"
    assert r["trends"]["ring"]["measured"] == "falling"
    assert r["trends"]["star"]["measured"] == "flat"
    # fig. 6.10 b: the offset time shrinks with the coupling strength (all-to-all and ring, as measured)
    for g in ("all-to-all", "ring"):
        for n in range(3, 7):
            o = r["offset_times"][g][str(n)]
            assert len(o["offset_time"]) == 2 and o["offset_time"][1] < o["offset_time"][0], (g, n, o)
