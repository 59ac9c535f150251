"""Dynamic primitives of the synergy CPG (SEED-DIGEST sec. 3-4): Van der Pol and
Andronov-Hopf limit-cycle oscillators and the point attractor of the one-shot movements.

Every function here works on whole state arrays -- all oscillators of all characters at once;
no Python loop over characters or oscillators runs per tick.

State layout: ``state`` is an array (n_chars, n_osc, 2). For a Van der Pol oscillator the two
components are (y, dy/dt); for a Hopf oscillator (x, y); for a point attractor (y, unused = 0).
Units: time in seconds, frequencies in rad/s; the state components are dimensionless (dy/dt in
1/s).

Equations (thesis numbers):

* Van der Pol (4.2), with noise v (4.8) and velocity coupling (4.9)::

      y'' + zeta (y^2 - a) y' + w0^2 y + v = k sum_{j != i} (y_j' - y_i')

  For small ``eps = zeta a / w0`` the limit cycle has amplitude ``2 sqrt(a)`` in y and
  ``2 sqrt(a) w0`` in y', period ``~ 2 pi / w0`` (``(2 pi / w0)(1 + eps^2/16)`` to second order).
* Andronov-Hopf (2.3): ``x' = zeta (a - r^2) x - w y``, ``y' = zeta (a - r^2) y + w x``; limit
  cycle radius ``sqrt(a)``, period ``2 pi / w`` exactly, counter-clockwise in (x, y).
* Point attractor (4.3): ``y' = u y (1 - y) + p(t)``, y clipped to [0, 1]; u < 0 rests at 0,
  u > 0 at 1; solution ``y = (1 + tanh(u (t - t0) / 2)) / 2`` (4.4), velocity
  ``u / 4 (1 - tanh^2(u (t - t0) / 2))`` (4.5), bell-shaped. The trigger flips the sign of u and
  switches on a short pulse p (sign of the new u) that moves the state off the now unstable
  fixed point, so the transition starts at a well-defined time (end of ch. 4.3.4).

They live in ``learning`` because both halves need them: the phase-plane maps are trained on the
oscillators' limit cycles offline, and ``controllers`` integrates them every tick (imports point
one way, learning <- controllers).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from synergait.angles import TWO_PI


# ---------------------------------------------------------------------------------------------
# vector fields; every parameter broadcasts against state[..., 0] (shape (n_chars, n_osc))


def vdp_field(state: np.ndarray, zeta, a, w0, k=0.0, v=0.0, coupled: np.ndarray | None = None) -> np.ndarray:
    """Time derivative of Van der Pol states (..., n_osc, 2) -> (..., n_osc, 2).

    zeta, a, w0 [rad/s], k (velocity-coupling gain [1/s]) and v (dynamic noise, eq. 4.8) broadcast
    to (..., n_osc). ``coupled``: bool (n_osc,) marks the oscillators that take part in the
    velocity coupling of eq. 4.9 (default: all); the coupling sums over the other coupled
    oscillators of the same character.
    """
    y = state[..., 0]
    yd = state[..., 1]
    ydd = -zeta * (y * y - a) * yd - (w0 * w0) * y - v
    if np.any(k):  # sum_{j != i} (y_j' - y_i') = sum_j y_j' - n y_i'

        if coupled is None:
            n = y.shape[-1]
            ydd = ydd + k * (yd.sum(axis=-1, keepdims=True) - n * yd)
        else:
            c = coupled.astype(float)
            ydc = yd * c
            ydd = ydd + c * k * (ydc.sum(axis=-1, keepdims=True) - c.sum() * ydc)
    return np.stack([yd, ydd], axis=-1)


def hopf_field(state: np.ndarray, zeta, a, w) -> np.ndarray:
    """Time derivative of Andronov-Hopf states (..., n_osc, 2) (eq. 2.3); parameters broadcast."""
    x = state[..., 0]
    y = state[..., 1]
    g = zeta * (a - (x * x + y * y))
    return np.stack([g * x - w * y, g * y + w * x], axis=-1)


def point_attractor_field(y: np.ndarray, u, pulse=0.0) -> np.ndarray:
    """Time derivative of point-attractor values y (...) (eq. 4.3 plus the trigger pulse) [1/s]."""
    return u * y * (1.0 - y) + pulse


# ---------------------------------------------------------------------------------------------
# integrator


def rk4_step(field: Callable[[np.ndarray], np.ndarray], state: np.ndarray, dt: float) -> np.ndarray:
    """One classical Runge-Kutta step of ``state' = field(state)`` with fixed dt [s]; returns a new array."""
    k1 = field(state)
    k2 = field(state + (0.5 * dt) * k1)
    k3 = field(state + (0.5 * dt) * k2)
    k4 = field(state + dt * k3)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def simulate(field: Callable[[np.ndarray], np.ndarray], state0: np.ndarray, dt: float, n_steps: int,
             every: int = 1) -> np.ndarray:
    """Integrate ``n_steps`` RK4 steps from state0; returns the states (n_steps // every + 1, *state0.shape)
    including the initial one (offline helper for training and tests)."""
    out = [np.array(state0, dtype=float)]
    s = out[0]
    for t in range(1, n_steps + 1):
        s = rk4_step(field, s, dt)
        if t % every == 0:
            out.append(s)
    return np.stack(out)


# ---------------------------------------------------------------------------------------------
# limit-cycle measurements (offline: Sigma, period, training samples)


def vdp_limit_cycle(zeta: float, a: float, w0: float, n_samples: int, settle_periods: float = 60.0,
                    rtol: float = 1e-11) -> tuple[np.ndarray, float]:
    """Equidistant samples of the uncoupled Van der Pol limit cycle over one period.

    Returns (cycle (n_samples, 2) of (y, y'), period [s]). Sample 0 is the maximum of y (y' = 0),
    the cycle then runs on in time (clockwise in the (y, y') plane). The period is measured from
    the settled solution (successive maxima of y, located by event detection), not taken from
    theory. Integrated with scipy's DOP853 at tight tolerances (offline helper).
    """
    from scipy.integrate import solve_ivp

    if not (zeta > 0 and a > 0 and w0 > 0):
        raise ValueError(f"vdp_limit_cycle: zeta, a, w0 must be positive, got {zeta}, {a}, {w0}")
    w2 = w0 * w0

    def f(t, s):
        y, v = s
        return (v, -zeta * (y * y - a) * v - w2 * y)

    def maximum(t, s):  # y' crossing zero from above: a maximum of y
        return s[1]

    maximum.direction = -1.0
    T0 = TWO_PI / w0
    sol = solve_ivp(f, (0.0, settle_periods * T0), (2.0 * np.sqrt(a), 0.0), method="DOP853", rtol=rtol,
                    atol=rtol, events=maximum, dense_output=True)
    tm = sol.t_events[0]
    if len(tm) < 3:
        raise RuntimeError("vdp_limit_cycle: no oscillation found")
    period = float(tm[-1] - tm[-2])
    t_s = tm[-2] + np.arange(n_samples) * (period / n_samples)
    return sol.sol(t_s).T.copy(), period


def vdp_period(zeta: float, a: float, w0: float) -> float:
    """Measured period [s] of the uncoupled Van der Pol limit cycle."""
    return vdp_limit_cycle(zeta, a, w0, 8)[1]


def point_attractor_solution(t: np.ndarray, u: float, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Analytic solution (4.4) and its velocity (4.5) at times t [s]: (y, y')."""
    th = np.tanh(0.5 * u * (np.asarray(t, dtype=float) - t0))
    return 0.5 * (1.0 + th), 0.25 * u * (1.0 - th * th)


def phase_of(z: np.ndarray) -> np.ndarray:
    """Phase angle in [0, 2 pi) of Sigma-scaled oscillator states z (..., 2) (counter-clockwise)."""
    return np.mod(np.arctan2(z[..., 1], z[..., 0]), TWO_PI)
