"""Navigation and following of many characters (thesis ch. 2.5, 5.1.1.2, 5.2.1; SEED-DIGEST sec. 5, 7, 8).

Heading dynamics (eq. 5.7)::

    dphi_i/dt = g_goal h_goal + g_avoid sum_j h_avoid + g_pcoll sum_j h_pcoll

* ``h_goal = -sin(phi_i - phi_goal)`` (eq. 5.8).
* ``h_avoid = sin(phi_i - phi_ij) exp(-(phi_ij - phi_i)^2 / 2 s_phi^2) exp(-d_ij^2 / 2 s_d^2)``
  (eq. 5.9, 5.10), zero for ``|phi_i - phi_ij| >= pi/2`` or ``d_ij > 4 m``; ``s_phi = pi/6``,
  ``s_d = 1.5..2 m`` (1.5 here).
* ``h_pcoll``: the same form for j's position at the predicted closest approach under
  straight-line motion (eq. 5.11), at ``tau = -v_ij . d_ij / |v_ij|^2``: direction and distance
  of that predicted position seen from i; only while approaching (``v_ij . d_ij < 0``) and when
  a collision is likely (predicted minimum distance below ``pcoll_miss``) and j moves (the
  thesis' "moving obstacle"; static columns and standing agents act through h_avoid only); zero
  beyond 8 m or for ``|dphi| >= pi/2``.

The thesis writes the three terms with unit weights; with unit weights a repeller straight ahead
can never beat the goal term (``|sin x| exp(-x^2/..) < |sin x|``), so the weights ``g_*`` are
parameters (:class:`NavParams`). A small ``side_bias`` (pass on the right) breaks the symmetry of
head-on encounters, where a repeller exactly ahead is an unstable equilibrium of eq. 5.9.

Walking direction (ch. 5.2.1.2): the navigation heading phi is low-pass filtered with a time
constant of one step cycle into the walking heading theta; the turn rate |dtheta/dt| is capped
at the curved gaits' maximum rate and the morph weights straight / left / right are
proportional to it (1 at the maximum), :func:`turn_weights`; :func:`balanced_turn_weights` adds
the emotional-style balance of eq. 5.12.

Following (eq. 2.36, 2.44, 5.5, 5.6): the follower's oscillator frequency depends on the signed
distance to its leader, linearly (``w = w0 + m d``; contracting for m > 0) or through the
sigmoid morph ``eta = 1 / (1 + exp(-gamma d))`` between a slow and a fast eigenfrequency.

All functions take arrays over all agents (agents on the first axis); pairwise terms are
(n_agents, n_others) arrays. No Python loop over agents.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from synergait.angles import TWO_PI, wrap


@dataclass(frozen=True)
class NavParams:
    """Constants of the heading dynamics. Angles [rad], distances [m], rates [rad/s]."""

    sigma_phi: float = np.pi / 6.0  # thesis
    sigma_d: float = 1.5  # thesis: 1.5 .. 2 m
    avoid_range: float = 4.0  # thesis cut-off of h_avoid
    pcoll_range: float = 8.0  # thesis cut-off of h_pcoll
    pcoll_miss: float = 1.5  # h_pcoll only when the predicted minimum distance is below this
    pcoll_horizon: float = np.inf  # h_pcoll ignores closest approaches further ahead in time [s]
    moving_speed: float = 0.05  # h_pcoll acts for moving obstacles only (other pedestrians) [m/s]
    angle_cutoff: float = np.pi / 2.0  # thesis cut-off |phi_i - phi_ij| >= pi/2
    gain_goal: float = 1.0
    gain_avoid: float = 1.0
    gain_pcoll: float = 5.0
    side_bias: float = -0.15  # added to phi_i - phi_ij inside the sine: < 0 = pass on the right
    max_nav_rate: float = 1.5  # cap of dphi/dt
    max_turn_rate: float = 1.2  # turn rate of the curved gaits: morph weight 1

#: eq. 5.12: the emotional straight style's share of the balanced mixture at zero turn rate; the
#: left / right turn styles share the rest as (1 + beta) / 2 and (1 - beta) / 2 of it
BALANCED_STRAIGHT = 0.75
#: phase samples of one cycle when the mean of the step velocity g is taken numerically
PACE_SAMPLES = 256


def heading_vectors(theta: np.ndarray) -> np.ndarray:
    """Unit vectors (..., 2) of headings theta (...) [rad] (counter-clockwise from +x)."""
    return np.stack([np.cos(theta), np.sin(theta)], axis=-1)


def h_goal(phi: np.ndarray, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Goal term (eq. 5.8): phi (n,), pos (n, 2), goal (n, 2) -> (n,)."""
    d = goal - pos
    return -np.sin(phi - np.arctan2(d[:, 1], d[:, 0]))


def repeller(phi: np.ndarray, direction: np.ndarray, distance: np.ndarray, cutoff: float,
             p: NavParams) -> np.ndarray:
    """``sin(phi_i - phi_ij) exp(-dphi^2 / 2 s_phi^2) exp(-d^2 / 2 s_d^2)`` with the thesis'
    cut-offs; phi (n,), direction and distance (n, m) -> (n, m)."""
    dphi = wrap(phi[:, None] - direction)
    term = (np.sin(dphi + p.side_bias) * np.exp(-dphi ** 2 / (2.0 * p.sigma_phi ** 2))
            * np.exp(-distance ** 2 / (2.0 * p.sigma_d ** 2)))
    keep = (np.abs(dphi) < p.angle_cutoff) & (distance <= cutoff)
    return np.where(keep, term, 0.0)


def h_avoid(phi: np.ndarray, pos: np.ndarray, others: np.ndarray, radii=0.0, exclude_self: bool = False,
            p: NavParams = NavParams()) -> np.ndarray:
    """Instantaneous avoidance (eq. 5.9): phi (n,), pos (n, 2), others (m, 2) -> terms (n, m).

    radii: (m,) or scalar: the obstacles' radii [m]; the distance is measured to their surface
    (0 for point-like characters). exclude_self: others is pos itself (drop the diagonal).
    """
    d = others[None, :, :] - pos[:, None, :]  # (n, m, 2)
    dist = np.maximum(np.hypot(d[..., 0], d[..., 1]) - radii, 0.0)
    out = repeller(phi, np.arctan2(d[..., 1], d[..., 0]), dist, p.avoid_range, p)
    if exclude_self:
        np.fill_diagonal(out, 0.0)
    return out


class Prediction(NamedTuple):
    tau: np.ndarray  # (n, m) time of closest approach [s] (0 where not approaching)
    approaching: np.ndarray  # (n, m) bool
    miss: np.ndarray  # (n, m) predicted minimum distance [m]
    direction: np.ndarray  # (n, m) direction of j's predicted position seen from i [rad]
    reach: np.ndarray  # (n, m) distance from i to j's predicted position [m]


def predict_closest_approach(pos, vel, others, others_vel) -> Prediction:
    """Closest approach under straight-line motion: pos, vel (n, 2); others, others_vel (m, 2)."""
    d = others[None, :, :] - pos[:, None, :]  # (n, m, 2)  d_ij = p_j - p_i
    v = others_vel[None, :, :] - vel[:, None, :]  # (n, m, 2)  v_ij = v_j - v_i
    vd = np.einsum("nmk,nmk->nm", v, d)
    vv = np.einsum("nmk,nmk->nm", v, v)
    approaching = (vd < 0.0) & (vv > 1e-12)
    tau = np.where(approaching, -vd / np.where(vv > 1e-12, vv, 1.0), 0.0)
    rel = d + v * tau[..., None]
    miss = np.hypot(rel[..., 0], rel[..., 1])
    fut = d + others_vel[None, :, :] * tau[..., None]  # j's predicted position relative to i now
    return Prediction(tau=tau, approaching=approaching, miss=miss,
                      direction=np.arctan2(fut[..., 1], fut[..., 0]), reach=np.hypot(fut[..., 0], fut[..., 1]))


def h_pcoll(phi, pos, vel, others, others_vel, exclude_self: bool = False, p: NavParams = NavParams(),
            pred: Prediction | None = None) -> np.ndarray:
    """Predictive avoidance (eq. 5.11): terms (n, m), zero unless approaching."""
    pred = predict_closest_approach(pos, vel, others, others_vel) if pred is None else pred
    out = repeller(phi, pred.direction, pred.reach, p.pcoll_range, p)
    moving = np.hypot(others_vel[:, 0], others_vel[:, 1]) > p.moving_speed  # (m,)
    out = np.where(pred.approaching & (pred.miss < p.pcoll_miss) & (pred.tau <= p.pcoll_horizon) & moving[None, :],
                   out, 0.0)
    if exclude_self:
        np.fill_diagonal(out, 0.0)
    return out


def heading_rate(phi, pos, vel, goal, obstacles=None, obstacle_radii=0.0, p: NavParams = NavParams(),
                 active=None, goal_weight=1.0, present=None, avoid_weight=1.0) -> np.ndarray:
    """dphi/dt of all agents (eq. 5.7), capped at ``p.max_nav_rate``.

    phi (n,) navigation headings; pos, vel, goal (n, 2); obstacles (m, 2) static columns with
    radii (m,) or scalar; active (n,) bool: agents that still walk (all others count as
    obstacles only); present (n,) bool: agents that are in the scene at all (default: all);
    goal_weight, avoid_weight: scalar or (n,) factors on the goal term and on the avoidance of
    other agents. Returns (n,).
    """
    n = len(phi)
    w = 1.0 if present is None else np.asarray(present, dtype=float)[None, :]
    rate = p.gain_goal * goal_weight * h_goal(phi, pos, goal)
    others = p.gain_avoid * (w * h_avoid(phi, pos, pos, 0.0, exclude_self=True, p=p)).sum(axis=1)
    others = others + p.gain_pcoll * (w * h_pcoll(phi, pos, vel, pos, vel, exclude_self=True, p=p)).sum(axis=1)
    rate = rate + avoid_weight * others
    if obstacles is not None and len(obstacles):
        obs = np.asarray(obstacles, dtype=float).reshape(-1, 2)
        rate = rate + p.gain_avoid * h_avoid(phi, pos, obs, obstacle_radii, p=p).sum(axis=1)
    rate = np.clip(rate, -p.max_nav_rate, p.max_nav_rate)
    if active is not None:
        rate = np.where(active, rate, 0.0)
    return rate if rate.shape == (n,) else np.broadcast_to(rate, (n,))


def lowpass_heading(theta: np.ndarray, phi: np.ndarray, dt: float, period: np.ndarray | float,
                    max_turn_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the first-order low-pass ``theta' = wrap(phi - theta) / T`` (T = one step cycle
    [s], per agent), the rate capped at the curved gaits' ``max_turn_rate``.
    Returns (new theta (n,), turn rate dtheta/dt (n,))."""
    rate = np.clip(wrap(phi - theta) / period, -max_turn_rate, max_turn_rate)
    return wrap(theta + dt * rate), rate


def turn_weights(turn_rate: np.ndarray, max_turn_rate: float) -> np.ndarray:
    """Morph weights (n, 3) = (straight, left, right) from the turn rate (n,) [rad/s]: eta =
    |rate| / max_rate (clipped to [0, 1]) goes to left for rate > 0 and to right for rate <= 0
    (ch. 5.2.1.2); straight = 1 - eta. Rows sum to 1."""
    r = np.asarray(turn_rate, dtype=float)
    eta = np.clip(np.abs(r) / max_turn_rate, 0.0, 1.0)
    left = np.where(r > 0.0, eta, 0.0)
    right = np.where(r > 0.0, 0.0, eta)
    return np.stack([1.0 - eta, left, right], axis=-1)


def balanced_turn_weights(turn_rate: np.ndarray, max_turn_rate: float, beta_lr) -> np.ndarray:
    """Weights (n, 3) = (emotional straight, left, right) with the balanced mixture of eq. 5.12 at
    zero turn rate (3/4 emotional, (1 + beta)/8 left, (1 - beta)/8 right, 0 < beta < 1) and a
    piece-wise linear morph towards pure left or pure right curved walking as |rate| reaches the
    maximum. beta_lr: scalar or (n,). Rows sum to 1."""
    w = turn_weights(turn_rate, max_turn_rate)
    eta = w[:, 1] + w[:, 2]
    beta = np.broadcast_to(np.asarray(beta_lr, dtype=float), eta.shape)
    turn = 0.5 * (1.0 - BALANCED_STRAIGHT)
    base = np.stack([np.full_like(eta, BALANCED_STRAIGHT), (1.0 + beta) * turn, (1.0 - beta) * turn], axis=-1)
    return (1.0 - eta)[:, None] * base + w[:, 1:2] * np.array([0.0, 1.0, 0.0]) + w[:, 2:3] * np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------------
# following: distance-frequency coupling


def distance_frequency(omega0, m, distance):
    """Eq. 2.36: ``w = w0 + m d`` [rad/s]; d = leader position minus follower position [m]."""
    return omega0 + m * distance


def sigmoid_morph(distance, gamma, d0=0.0):
    """Eq. 5.6: ``eta = 1 / (1 + exp(-gamma (d - d0)))`` in (0, 1)."""
    return 0.5 * (1.0 + np.tanh(0.5 * gamma * (np.asarray(distance, dtype=float) - d0)))


def sigmoid_frequency(distance, omega_slow, omega_fast, gamma, d0=0.0):
    """Eq. 5.5 with eta from eq. 5.6: ``w0 = eta w_fast + (1 - eta) w_slow`` [rad/s]."""
    eta = sigmoid_morph(distance, gamma, d0)
    return eta * omega_fast + (1.0 - eta) * omega_slow


def sigmoid_equilibrium(omega_leader, omega_slow, omega_fast, gamma, d0=0.0) -> float:
    """The distance at which the sigmoid follower walks at the leader's frequency."""
    eta = (omega_leader - omega_slow) / (omega_fast - omega_slow)
    return d0 + np.log(eta / (1.0 - eta)) / gamma


def along_track_distance(leader_pos, follower_pos, heading, gap=0.0):
    """Signed distance [m] of the leader ahead of each follower along the follower's heading,
    minus the desired gap: leader_pos (n, 2) or (2,), follower_pos (n, 2), heading (n,)."""
    return np.einsum("nk,nk->n", np.broadcast_to(leader_pos, follower_pos.shape) - follower_pos,
                     heading_vectors(heading)) - gap


def default_step_velocity(phase, pace: float = 1.4 / TWO_PI, ripple: float = 0.3):
    """g(phi) of eq. 2.43 [m/rad]: propagation per radian of gait phase, positive, two steps per
    cycle: ``pace (1 + ripple cos(2 phi))`` (mean ``pace``; 1.4 m stride by default)."""
    return pace * (1.0 + ripple * np.cos(2.0 * phase))


class FollowRun(NamedTuple):
    times: np.ndarray  # (T,) [s]
    follower: np.ndarray  # (T, n) positions [m]
    leader: np.ndarray  # (T,) positions [m]
    omega: np.ndarray  # (T, n) [rad/s]


def simulate_following(z0, phase0, leader0: float, leader_speed: float, t_end: float, dt: float = 0.01,
                       omega0: float | None = None, m=None, sigmoid: tuple | None = None,
                       g=default_step_velocity, record_every: int = 10) -> FollowRun:
    """Followers on a line (eq. 2.44): ``z' = phi' g(phi)``, ``phi' = w(A - z)`` with the leader at
    ``A(t) = leader0 + leader_speed t``. Vectorised over followers: z0, phase0 (n,).

    Frequency law: linear ``w = omega0 + m (A - z)`` (m scalar or (n,)) or, with
    ``sigmoid=(omega_slow, omega_fast, gamma, d0)``, the sigmoid of eq. 5.5/5.6.
    omega0 defaults to the leader's equivalent frequency ``leader_speed / mean(g)``.
    Explicit midpoint integration with step dt [s].
    """
    z = np.array(z0, dtype=float)
    ph = np.array(phase0, dtype=float)
    if omega0 is None:
        pace = float(np.mean(g(np.linspace(0.0, TWO_PI, PACE_SAMPLES, endpoint=False))))
        omega0 = leader_speed / pace

    def freq(t, zz):
        d = leader0 + leader_speed * t - zz
        if sigmoid is not None:
            return sigmoid_frequency(d, *sigmoid)
        return distance_frequency(omega0, m, d)

    n_steps = int(round(t_end / dt))
    rec_t, rec_z, rec_w, rec_a = [], [], [], []
    t = 0.0
    for step in range(n_steps + 1):
        w = freq(t, z)
        if step % record_every == 0:
            rec_t.append(t)
            rec_z.append(z.copy())
            rec_w.append(np.broadcast_to(w, z.shape).copy())
            rec_a.append(leader0 + leader_speed * t)
        if step == n_steps:
            break
        # midpoint step of (z, phase)
        zm = z + 0.5 * dt * w * g(ph)
        pm = ph + 0.5 * dt * w
        wm = freq(t + 0.5 * dt, zm)
        z = z + dt * wm * g(pm)
        ph = ph + dt * wm
        t = (step + 1) * dt
    return FollowRun(times=np.array(rec_t), follower=np.array(rec_z), leader=np.array(rec_a),
                     omega=np.array(rec_w))
