"""Heading dynamics (eq. 5.7-5.11), walking-direction morphs (5.12) and distance-frequency following (2.36, 2.44, 5.6)."""

import numpy as np
import pytest

from synergait.controllers import navigation as N
from synergait.controllers.crowd import Crowd

P = N.NavParams()


def _repeller_ref(phi_i, phi_ij, d, cutoff, p=P):
    """Scalar transcription of eq. 5.9 with the thesis' cut-offs (the oracle)."""
    dphi = (phi_i - phi_ij + np.pi) % (2 * np.pi) - np.pi
    if abs(dphi) >= p.angle_cutoff or d > cutoff:
        return 0.0
    return (np.sin(dphi + p.side_bias) * np.exp(-dphi ** 2 / (2 * p.sigma_phi ** 2))
            * np.exp(-d ** 2 / (2 * p.sigma_d ** 2)))


def _heading_rate_ref(phi, pos, vel, goal, p=P):
    """Per-agent loop over eq. 5.7 (goal + avoid + predictive), the oracle for the vectorised tick."""
    out = np.zeros(len(phi))
    for i in range(len(phi)):
        g = goal[i] - pos[i]
        r = -np.sin(phi[i] - np.arctan2(g[1], g[0]))
        for j in range(len(phi)):
            if j == i:
                continue
            d = pos[j] - pos[i]
            r += p.gain_avoid * _repeller_ref(phi[i], np.arctan2(d[1], d[0]), np.hypot(*d), p.avoid_range)
            v = vel[j] - vel[i]
            vd = v @ d
            if vd < 0 and v @ v > 1e-12 and np.hypot(*vel[j]) > p.moving_speed:
                tau = -vd / (v @ v)
                miss = np.hypot(*(d + v * tau))
                fut = d + vel[j] * tau
                if miss < p.pcoll_miss:
                    r += p.gain_pcoll * _repeller_ref(phi[i], np.arctan2(fut[1], fut[0]), np.hypot(*fut), p.pcoll_range)
        out[i] = np.clip(r, -p.max_nav_rate, p.max_nav_rate)
    return out


def test_goal_term_turns_towards_the_goal():
    pos = np.zeros((3, 2))
    goal = np.array([[1.0, 0.0]] * 3)
    rate = N.h_goal(np.array([0.5, -0.5, 0.0]), pos, goal)
    assert rate[0] == pytest.approx(-np.sin(0.5))  # heading left of the goal: turn right
    assert rate[1] == pytest.approx(np.sin(0.5))
    assert rate[2] == pytest.approx(0.0)


def test_avoid_term_repels_with_thesis_cutoffs():
    phi = np.array([0.0])
    here = np.zeros((1, 2))
    left = N.h_avoid(phi, here, np.array([[2.0, 0.6]]))[0, 0]  # obstacle ahead-left
    right = N.h_avoid(phi, here, np.array([[2.0, -0.6]]))[0, 0]
    assert left < 0.0 < right  # turn away from it
    d, ang = np.hypot(2.0, 0.6), np.arctan2(0.6, 2.0)
    assert left == pytest.approx(_repeller_ref(0.0, ang, d, 4.0))
    assert N.h_avoid(phi, here, np.array([[-2.0, 0.1]]))[0, 0] == 0.0  # behind: |dphi| >= pi/2
    assert N.h_avoid(phi, here, np.array([[4.1, 0.0]]))[0, 0] == 0.0  # beyond 4 m
    assert N.h_avoid(phi, here, np.array([[3.9, 0.0]]))[0, 0] != 0.0
    # a column's radius shortens the distance
    assert abs(N.h_avoid(phi, here, np.array([[3.0, 0.5]]), radii=1.0)[0, 0]) > abs(
        N.h_avoid(phi, here, np.array([[3.0, 0.5]]))[0, 0])


def test_predictive_term_only_while_approaching():
    pos = np.array([[0.0, 0.0]])
    vel = np.array([[1.3, 0.0]])
    other = np.array([[8.0, 0.4]])
    towards = N.h_pcoll(np.array([0.0]), pos, vel, other, np.array([[-1.3, 0.0]]))[0, 0]
    away = N.h_pcoll(np.array([0.0]), pos, vel, other, np.array([[2.0, 0.0]]))[0, 0]  # faster, same way
    assert towards < 0.0  # the encounter point lies ahead-left: turn right
    assert away == 0.0
    pred = N.predict_closest_approach(pos, vel, other, np.array([[-1.3, 0.0]]))
    assert pred.tau[0, 0] == pytest.approx(8.0 / 2.6)
    assert pred.miss[0, 0] == pytest.approx(0.4)
    assert pred.reach[0, 0] == pytest.approx(np.hypot(4.0, 0.4))


def test_vectorised_heading_rate_matches_the_loop_reference():
    rng = np.random.default_rng(4)
    n = 9
    pos = rng.uniform(-4, 4, (n, 2))
    vel = rng.normal(scale=1.0, size=(n, 2))
    goal = rng.uniform(-6, 6, (n, 2))
    phi = rng.uniform(-np.pi, np.pi, n)
    got = N.heading_rate(phi, pos, vel, goal)
    assert np.allclose(got, _heading_rate_ref(phi, pos, vel, goal), atol=1e-12)
    assert np.count_nonzero(got != N.h_goal(phi, pos, goal)) > 0  # the interaction terms contribute


def test_lowpass_heading_has_one_step_cycle_time_constant():
    theta = np.array([0.0])
    phi = np.array([0.3])
    dt, T = 0.001, 1.08
    for _ in range(int(round(T / dt))):
        theta, rate = N.lowpass_heading(theta, phi, dt, T, max_turn_rate=10.0)
    assert 0.3 - theta[0] == pytest.approx(0.3 * np.exp(-1.0), rel=1e-3)
    _, capped = N.lowpass_heading(np.array([0.0]), np.array([3.0]), dt, T, max_turn_rate=1.2)
    assert capped[0] == pytest.approx(1.2)


def test_turn_weights_straight_left_right():
    w = N.turn_weights(np.array([0.0, 0.6, -0.6, 1.2, -5.0]), max_turn_rate=1.2)
    assert np.allclose(w.sum(axis=1), 1.0)
    assert np.allclose(w[0], [1.0, 0.0, 0.0])
    assert np.allclose(w[1], [0.5, 0.5, 0.0])  # proportional to |dphi/dt|, left for dphi/dt > 0
    assert np.allclose(w[2], [0.5, 0.0, 0.5])
    assert np.allclose(w[3], [0.0, 1.0, 0.0])  # 1 at the maximum rate
    assert np.allclose(w[4], [0.0, 0.0, 1.0])


def test_balanced_turn_weights_eq_5_12():
    w = N.balanced_turn_weights(np.array([0.0, 1.2, -0.6]), 1.2, beta_lr=0.4)
    assert np.allclose(w[0], [0.75, 1.4 / 8, 0.6 / 8])
    assert np.allclose(w[1], [0.0, 1.0, 0.0])
    assert np.allclose(w[2], 0.5 * np.array([0.75, 1.4 / 8, 0.6 / 8]) + [0.0, 0.0, 0.5])
    assert np.allclose(w.sum(axis=1), 1.0)


def test_agent_walks_round_a_column_to_its_goal():
    crowd = Crowd([[0.0, 0.0]], [[10.0, 0.0]], columns=[[5.0, 0.05]], column_radius=0.3)
    run = crowd.run(20.0, record_every=1)
    clearance = np.hypot(*(run.pos[:, 0] - [5.0, 0.05]).T) - 0.3 - crowd.p.body_radius
    assert clearance.min() > 0.0  # never touches the column
    assert np.isfinite(run.arrival_time[0]) and run.arrival_time[0] < 2 * 10.0 / crowd.p.speed
    assert run.weights[:, 0, 1].max() > 0.1 and run.weights[:, 0, 2].max() > 0.1  # turned both ways
    assert np.allclose(run.weights.sum(axis=-1), 1.0)


# ---------------------------------------------------------------------------------------------
# following


def test_distance_frequency_follower_closes_and_holds_for_positive_m():
    run = N.simulate_following(z0=[-3.0, -3.0], phase0=[0.0, 1.0], leader0=0.0, leader_speed=1.3, t_end=30.0,
                               m=np.array([2.0, 5.0]))
    d = run.leader[:, None] - run.follower  # (T, 2)
    assert np.all(np.abs(d[0]) == pytest.approx(3.0))
    late = run.times > 20.0
    assert np.abs(d[late]).max() < 0.1  # closed onto the leader and holds it (gait ripple only)
    assert run.omega[-1] == pytest.approx(1.3 / (1.4 / (2 * np.pi)), rel=0.05)  # back at the leader's pace


def test_distance_frequency_follower_diverges_for_negative_m():
    run = N.simulate_following(z0=[-0.5], phase0=[0.0], leader0=0.0, leader_speed=1.3, t_end=12.0, m=-2.0)
    d = run.leader - run.follower[:, 0]
    assert d[-1] > 20 * d[0]  # exponential divergence
    assert run.follower[-1, 0] < run.follower[0, 0]  # walks backwards
    assert run.omega[-1, 0] < 0.0


def test_sigmoid_follower_holds_its_equilibrium_distance():
    w_l = 1.3 / (1.4 / (2 * np.pi))
    law = (0.7 * w_l, 1.5 * w_l, np.array([2.0, -2.0]), 1.0)  # (w_slow, w_fast, gamma, d0)
    run = N.simulate_following(z0=[-3.0, -3.0], phase0=[0.0, 0.0], leader0=0.0, leader_speed=1.3, t_end=40.0,
                               sigmoid=law)
    d = run.leader[:, None] - run.follower
    d_star = N.sigmoid_equilibrium(w_l, 0.7 * w_l, 1.5 * w_l, 2.0, 1.0)
    late = run.times > 30.0
    assert np.abs(d[late, 0] - d_star).max() < 0.1  # gamma > 0: contracting onto d*
    assert d[-1, 1] > 10.0 and d[-1, 1] > d[np.searchsorted(run.times, 30.0), 1]  # gamma < 0: falls behind


def test_sigmoid_morph_and_along_track_distance():
    assert N.sigmoid_morph(0.0, 3.0) == pytest.approx(0.5)
    assert N.sigmoid_morph(2.0, 3.0) == pytest.approx(1 / (1 + np.exp(-6.0)))
    d = N.along_track_distance(np.array([3.0, 4.0]), np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([0.0, np.pi / 2]),
                               gap=1.0)
    assert np.allclose(d, [2.0, 3.0])
