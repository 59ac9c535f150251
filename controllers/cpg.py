"""The online synergy CPG (SEED-DIGEST sec. 3-5): oscillators + phase-plane maps + synthesis +
style morphing + one-shot trigger, for many characters at once.

Per character c, tick by tick::

    periodic oscillators j (Van der Pol, eq. 4.2), velocity-coupled inside the character (4.9),
    dynamic noise v optional (4.8); one point attractor (4.3) for the one-shot source
    z_j = Sigma(w0_c) y_j                                   scaled phase plane, unit circle
    x_ci = m_ci + sum_j w_cij f_j(Rot(phi_cij) z_j)         (4.6, 4.7), phi = -2 pi tau / N
           + w_os_ci (f_os(y_os) - f_os(0))                 one-shot movement
    w_os_c = e_c w_T + (1 - e_c) sum_k eta_ck w_os_k         eq. 5.4 on the one-shot weights
    m_c, w_c, phi_c = sum_k eta_ck (m_k, w_k, phi_k)        style morph (5.4), per character
    w0_c = speed_c * w0(sum_k eta_ck T_k)                   eigenfrequency (5.5)

The whole state is one array ``state`` (n_chars, n_osc, 2): rows 0..J_p-1 are the periodic
oscillators (y, y'), row J_p (if the model has a one-shot source) is the point attractor (y, 0).
One RK4 step advances every oscillator of every character; the tick is array algebra only.
Between characters, Osc1 is coupled diffusively, ``z_c1' += sum_d K_cd (z_d1 - z_c1)`` (one matrix
product over the character axis per RK4 stage; see :meth:`SynergyCPG.set_coupling`).

Units: time [s], angles [rad], frequencies [rad/s]; phases in [0, 2 pi).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from synergait.angles import TWO_PI, wrap
from synergait.learning import mocap
from synergait.learning.oscillators import point_attractor_field, vdp_field
from synergait.learning.primitive_maps import PrimitiveMaps, maps_from_extras
from synergait.learning.synergy_model import SynergyModel

from . import cpg_kernel, kinematic
from .maps import LineTable, PolarTable, svr_predict
from .errors import ControllerError

#: up to this many characters the oscillators are integrated in plain floats (:meth:`SynergyCPG._rk4_scalar`)
SCALAR_MAX_CHARS = 4


_TABLE_CACHE: dict = {}
_BOUND_CACHE: dict = {}


def _cached_table(maps: PrimitiveMaps, r_max: float, n_r: int, n_theta: int) -> PolarTable:
    """The polar table of ``maps`` on this grid, built once per distinct set of maps (keyed by a
    digest of the SVR arrays; at most 8 kept)."""
    import hashlib

    h = hashlib.sha1()
    for m in maps.periodic:
        for arr in (m.support, m.dual, np.array([m.gamma, m.intercept])):
            h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    key = (h.hexdigest(), float(r_max), int(n_r), int(n_theta))
    if key not in _TABLE_CACHE:
        if len(_TABLE_CACHE) >= 8:
            _TABLE_CACHE.pop(next(iter(_TABLE_CACHE)))
        _TABLE_CACHE[key] = PolarTable.from_maps(maps.periodic, r_max, n_r, n_theta)
    return _TABLE_CACHE[key]


class CPGError(ControllerError, ValueError):
    """Bad arguments to the synergy CPG (unknown style, wrong shape); the message names the culprit."""


class SynergyCPG:
    """Synergy CPG for ``n_chars`` characters.

    model: SynergyModel (sources (J, N), styles). maps: PrimitiveMaps (default: read from
        ``model.extras``). dt [s]: tick length; substeps: RK4 steps per tick.
    styles: names of the styles that can be morphed (default: every periodic style); the
        morph weights start on ``style`` (default: the first of them).
    coupling_k [1/s]: velocity-coupling gain of eq. 4.9, scalar or (n_chars,).
    one_shot_style: style whose weights for the non-periodic source give the one-shot movement
        (default: the first non-periodic style, if any); one_shot_channels: "arms" (shoulders
        and elbows only, the thesis' finding), "all", or a bool mask (D,).
    phase0: initial gait phase (n_chars,) [rad] (default 0); all oscillators of a character start
        on the limit cycle at that phase.
    evaluator: "table" (polar lookup tables of the SVRs, fast) or "svr" (the kernel expansion,
        exact, slow; the reference the table is tested against).
    style_phase_shift: per morphable style (dict name -> cycles, or (K,)), a time shift of the
        style's whole pattern, ``x_k(t - shift_k T)`` (all its delays move together): aligns
        styles whose clips start at different events of the step cycle, so that a morph does not
        move the foot strikes (the physics reference aligns the turn styles' strikes with walk's).

    Attributes after each :meth:`step`: ``angles`` (n_chars, D) [rad], ``t`` [s]; ``state``
    (n_chars, n_osc, 2); ``m`` (n, D), ``w`` (n, J_p, D), ``phi`` (n, J_p, D) [rad], ``w0`` (n,)
    [rad/s]: the morphed parameters (views into work buffers, overwritten every tick).

    Control (each takes a character index array or bool mask, default all): :meth:`morph` /
    :meth:`set_style_weights` (eq. 5.4), :meth:`set_speed` (eq. 5.5), :meth:`trigger_one_shot`,
    :meth:`reset_phase` / :meth:`entrain` (phase from foot contact), :meth:`set_noise` (eq. 4.8).

    Many characters (SEED-DIGEST sec. 8): :meth:`set_coupling` couples Osc1 (periodic oscillator 0)
    of the characters diffusively through a coupling graph, in the scaled phase plane, after a
    contraction check (:meth:`osc1_jacobian_bound`, ContractionWarning when violated);
    :meth:`set_drive` pulls Osc1 towards an external periodic signal (music);
    :meth:`set_following` (eq. 2.36: ``w = w0 + m d``) / :meth:`set_omega_offset` shift the
    eigenfrequency per character; :meth:`set_amplitude` scales the synthesis weights (step size).
    Inside a character, the other oscillators follow Osc1 through the velocity coupling of eq. 4.9,
    which also holds Osc1 back: the pull a character feels as a whole is about 1/J_p of Osc1's.

    One-shot movement: the weights w_T of the non-periodic source come from the one-shot style
    (masked by ``one_shot_channels``) or from :meth:`set_one_shot_weights` (e.g. weights learned
    mid-transition, :func:`synergait.learning.one_shot.mid_transition_weights`); its delays are
    ignored (the fitter keeps them within N/8). Per character, :meth:`set_one_shot_blend` sets the
    eq. 5.4 weight e_c of the transition style against the character's own style mixture (whose
    weights on the non-periodic source are the morphable styles' own, zero for the shipped gaits):
    ``w_os_c = e_c w_T + (1 - e_c) sum_k eta_ck w_os_k`` (thesis fig. 5.6: dynamically changing morph
    weights and a trigger). e_c = 1 (the default) plays w_T on top of the gait. The rest value
    ``f_os(0)`` is subtracted so that an idle point attractor adds nothing.
    """

    def __init__(self, model: SynergyModel, maps: PrimitiveMaps | None = None, n_chars: int = 1,
                 dt: float = 1.0 / 60.0, *, substeps: int = 1, styles: Sequence[str] | None = None,
                 style: str | None = None, coupling_k=1.0, one_shot_style: str | None = None,
                 one_shot_channels="arms", phase0=None, evaluator: str = "table", style_phase_shift=None,
                 table_r_max: float = 2.5, table_n_r: int = 101, table_n_theta: int = 512):
        model.validate()
        if maps is None:
            maps = maps_from_extras(model.extras)
        if evaluator not in ("table", "svr"):
            raise CPGError(f"evaluator {evaluator!r}: expected 'table' or 'svr'")
        if n_chars < 1:
            raise CPGError(f"n_chars must be >= 1, got {n_chars}")
        if not dt > 0 or substeps < 1:
            raise CPGError(f"dt must be > 0 and substeps >= 1, got dt={dt}, substeps={substeps}")
        self.model, self.maps = model, maps
        self.n_chars, self.dt, self.substeps = int(n_chars), float(dt), int(substeps)
        self.evaluator = evaluator
        self.pidx = np.asarray(maps.periodic_index, dtype=np.int64)
        self.Jp = len(self.pidx)
        self.has_one_shot = maps.one_shot is not None
        self.n_osc = self.Jp + (1 if self.has_one_shot else 0)
        N = model.n_samples
        D = model.n_channels

        if styles is None:
            styles = [s.name for s in model.styles.values() if s.periodic]
        if not styles:
            raise CPGError("the model has no periodic style to drive the CPG with")
        for name in styles:
            if name not in model.styles:
                raise CPGError(f"unknown style {name!r} (model styles: {', '.join(model.styles)})")
        self.style_names = tuple(styles)
        K = len(styles)
        st = [model.styles[n] for n in styles]
        self._means = np.stack([s.means for s in st])  # (K, D)
        # per-source-major layout (K, Jp, D): sums over sources run along a middle axis
        self._weights = np.stack([s.weights[:, self.pidx].T for s in st])  # (K, Jp, D)
        phi = np.stack([-TWO_PI * s.delays[:, self.pidx].T / N for s in st])  # (K, Jp, D)
        if style_phase_shift is not None:  # delay every source of style k by shift_k cycles: x_k(t - shift_k T)
            shift = np.asarray([style_phase_shift.get(n, 0.0) for n in styles] if isinstance(style_phase_shift, dict)
                               else style_phase_shift, dtype=float)
            if shift.shape != (len(styles),) or not np.all(np.isfinite(shift)):
                raise CPGError(f"style_phase_shift must give one finite shift per style {tuple(styles)}, "
                               f"got {style_phase_shift!r}")
            phi = phi - TWO_PI * shift[:, None, None]
        # delays as rotation angles. A model with canonical styles (learning.anechoic.canonicalize)
        # stores delays that blend as they are (whole periods included); otherwise each style's are
        # taken on the shortest arc from the first style's (removes whole-period ambiguities only)
        if not model.info.get("canonical_styles"):
            phi0 = wrap(phi[:1])
            phi = phi0 + wrap(phi - phi0)
        self._phi = phi
        self._phi_scale = (table_n_theta / TWO_PI) if evaluator == "table" else 1.0
        self._periods = np.array([s.period_s for s in st])  # (K,)
        self._morph_flat = np.concatenate([self._means.reshape(K, -1), self._weights.reshape(K, -1),
                                           self._phi.reshape(K, -1) * self._phi_scale], axis=1)  # (K, D + 2 D Jp)
        self._D = D
        self._morph_buf = np.empty((int(n_chars), self._morph_flat.shape[1]))

        # one-shot
        self.one_shot_style = None
        self._w_os = np.zeros(D)
        self._w_os_styles = np.zeros((K, D))  # the morphable styles' own weights on the non-periodic source
        self.one_shot_eta = np.ones(int(n_chars))  # eq. 5.4 weight of the one-shot (transition) weights
        if self.has_one_shot:
            self._w_os_styles = np.stack([s.weights[:, maps.one_shot_index] for s in st])
            if one_shot_style is None:
                cands = [s.name for s in model.styles.values() if not s.periodic]
                one_shot_style = cands[0] if cands else None
            if one_shot_style is not None:
                if one_shot_style not in model.styles:
                    raise CPGError(f"unknown one-shot style {one_shot_style!r} (model styles: "
                                   f"{', '.join(model.styles)})")
                mask = self._channel_mask(one_shot_channels)
                self._w_os = np.where(mask, model.styles[one_shot_style].weights[:, maps.one_shot_index], 0.0)
                self.one_shot_style = one_shot_style

        # evaluators
        if evaluator == "table":
            if table_n_theta < 8 or table_n_theta & (table_n_theta - 1):
                raise CPGError(f"table_n_theta must be a power of two >= 8, got {table_n_theta}")
            tab = _cached_table(maps, table_r_max, table_n_r, table_n_theta)
            self._table = tab
            self._os_table = LineTable.from_map(maps.one_shot) if self.has_one_shot else None
            M = tab.n_theta
            cells = np.empty((self.Jp, tab.n_r, M), dtype=complex)  # value + i * angular increment
            cells.real = tab.values[:, :, :M]
            cells.imag = tab.values[:, :, 1:] - tab.values[:, :, :M]
            self._cells = cells.reshape(-1)
            self._src_off = (np.arange(self.Jp) * (tab.n_r * M))[None, :, None]  # (1, Jp, 1)
            self._angle_offset = 16.0 * M  # keeps angle + phi positive for morph weights in [-2, 3]
            shape = (self.n_chars, self.Jp, D)
            self._buf = (np.empty(shape), np.empty(shape, dtype=np.int64), np.empty(shape),
                         np.empty(shape, dtype=complex), np.empty(shape, dtype=complex),
                         np.empty(shape), np.empty(shape))
        self._f_os0 = float(svr_predict(maps.one_shot, np.zeros((1, 1)))[0]) if self.has_one_shot else 0.0

        # per-character parameters
        n = self.n_chars
        self.style_weights = np.zeros((n, K))
        k0 = self.style_names.index(style) if style is not None else 0
        if style is not None and style not in self.style_names:
            raise CPGError(f"style {style!r} is not among the morphable styles {self.style_names}")
        self.style_weights[:, k0] = 1.0
        self.speed = np.ones(n)
        self.coupling_k = np.broadcast_to(np.asarray(coupling_k, dtype=float), (n,)).copy()
        # inter-character coupling of Osc1 (SEED-DIGEST sec. 8), off until set_coupling / set_drive
        self.omega_offset = np.zeros(n)  # [rad/s] added to w0 (distance-frequency following, eq. 2.36)
        self.amplitude = np.ones(n)  # factor on the synthesis weights (step size)
        self._lap = None  # (n, n) Laplacian of the Osc1 coupling graph, dense or scipy sparse
        self.coupling_graph = None
        self.osc1_certificate = None
        self.drive_gain = np.zeros(n)  # [1/s] gain of an external phase signal (music) on Osc1
        self._drive_fn = None
        self._sig = None  # (s_y, s_v) of the current tick
        self.noise = np.zeros((n, self.n_osc))  # dynamic noise v (eq. 4.8), held over a tick
        self.u = -np.full(n, maps.u_abs)  # point attractor at rest at 0
        self.pulse_left = np.zeros(n)  # [s] of trigger pulse still to apply
        self._pulse = np.zeros(n)  # pulse input [1/s] during the current substep
        self.t = 0.0
        self._coupled = np.zeros(self.n_osc)
        self._coupled[:self.Jp] = 1.0
        self.state = np.zeros((n, self.n_osc, 2))
        self._sigma_of = None  # the w0 array scaled_state's Sigma was computed for
        self._update_morph()
        ph = np.zeros(n) if phase0 is None else np.broadcast_to(np.asarray(phase0, dtype=float), (n,))
        self.reset_phase(np.ones(n, dtype=bool), ph)
        self.angles = self._synthesize()
        self._prev_angles = self.angles.copy()

    # -- configuration -------------------------------------------------------------------------

    def _channel_mask(self, spec) -> np.ndarray:
        ch = self.model.channels
        if isinstance(spec, str):
            if spec == "all":
                return np.ones(len(ch), dtype=bool)
            if spec == "arms":
                return np.array([("shoulder" in c or "elbow" in c) for c in ch])
            raise CPGError(f"one_shot_channels {spec!r}: expected 'arms', 'all' or a bool mask")
        mask = np.asarray(spec, dtype=bool)
        if mask.shape != (len(ch),):
            raise CPGError(f"one_shot_channels mask has shape {mask.shape}, expected ({len(ch)},)")
        return mask

    def _chars(self, chars) -> np.ndarray:
        """Index array or bool mask of characters -> index array."""
        if chars is None:
            return np.arange(self.n_chars)
        idx = np.asarray(chars)
        if idx.dtype == bool:
            if idx.shape != (self.n_chars,):
                raise CPGError(f"character mask has shape {idx.shape}, expected ({self.n_chars},)")
            return np.flatnonzero(idx)
        idx = np.atleast_1d(idx).astype(np.int64)
        if idx.size and (idx.min() < -self.n_chars or idx.max() >= self.n_chars):
            raise CPGError(f"character index {idx.max() if idx.max() >= self.n_chars else idx.min()} out of "
                           f"range for {self.n_chars} characters")
        return idx

    def set_style_weights(self, weights, chars=None) -> None:
        """Morph weights eta (n_sel, K) or (K,) over :attr:`style_names` for the selected characters
        (index array / bool mask; default all). Rows should sum to 1 (eq. 5.4 is the K = 2 case)."""
        idx = self._chars(chars)
        w = np.asarray(weights, dtype=float)
        K = len(self.style_names)
        if w.shape[-1] != K:
            raise CPGError(f"style weights have {w.shape[-1]} columns, expected {K} ({', '.join(self.style_names)})")
        self.style_weights[idx] = np.broadcast_to(w, (len(idx), K))
        self._update_morph()

    def morph(self, eta, style_a: str, style_b: str, chars=None) -> None:
        """Eq. 5.4: parameters = eta * style_a + (1 - eta) * style_b; eta scalar or (n_sel,)."""
        for s in (style_a, style_b):
            if s not in self.style_names:
                raise CPGError(f"style {s!r} is not among the morphable styles {self.style_names}")
        idx = self._chars(chars)
        eta = np.broadcast_to(np.asarray(eta, dtype=float), (len(idx),))
        w = np.zeros((len(idx), len(self.style_names)))
        w[:, self.style_names.index(style_a)] += eta
        w[:, self.style_names.index(style_b)] += 1.0 - eta
        self.style_weights[idx] = w
        self._update_morph()

    def set_speed(self, factor, chars=None) -> None:
        """Eigenfrequency factor (eq. 5.5): w0 = factor * w0 of the morphed style's period."""
        idx = self._chars(chars)
        f = np.broadcast_to(np.asarray(factor, dtype=float), (len(idx),))
        if np.any(f <= 0):
            raise CPGError(f"speed factor must be positive, got {f.min()}")
        self.speed[idx] = f
        self._update_morph()

    def set_noise(self, v) -> None:
        """Dynamic noise v (n_chars, n_osc) (eq. 4.8) added to the periodic oscillators for the next ticks."""
        v = np.asarray(v, dtype=float)
        self.noise = np.broadcast_to(v, (self.n_chars, self.n_osc)).copy()

    def set_one_shot_weights(self, weights) -> None:
        """The one-shot movement's weights w_T (D,) on the non-periodic source, used as given (no
        channel mask): e.g. weights learned mid-transition."""
        if not self.has_one_shot:
            raise CPGError("the model has no non-periodic source: no one-shot weights to set")
        w = np.asarray(weights, dtype=float)
        if w.shape != (self._D,) or not np.all(np.isfinite(w)):
            raise CPGError(f"one-shot weights must be finite with shape ({self._D},), got shape {w.shape}")
        self._w_os = w.copy()

    def set_one_shot_blend(self, eta, chars=None) -> None:
        """Eq. 5.4 weight e (scalar or (n_sel,), in [0, 1]) of the one-shot weights w_T against the
        selected characters' own style mixture: ``w_os = e w_T + (1 - e) sum_k eta_k w_os_k``."""
        idx = self._chars(chars)
        e = np.broadcast_to(np.asarray(eta, dtype=float), (len(idx),))
        if np.any(~np.isfinite(e)) or np.any(e < 0) or np.any(e > 1):
            raise CPGError(f"one-shot blend weights must lie in [0, 1], got {e.min()}..{e.max()}")
        self.one_shot_eta[idx] = e

    def one_shot_weights(self) -> np.ndarray:
        """The blended one-shot weights per character (n_chars, D) (eq. 5.4, :meth:`set_one_shot_blend`)."""
        e = self.one_shot_eta[:, None]
        w = e * self._w_os[None, :]
        if self._w_os_styles.any():
            w = w + (1.0 - e) * (self.style_weights @ self._w_os_styles)
        return w

    def trigger_one_shot(self, chars) -> None:
        """Start the one-shot movement for the selected characters: flip the sign of u and apply the
        pulse (end of ch. 4.3.4). A second trigger replays the movement backwards (arm down)."""
        if not self.has_one_shot:
            raise CPGError("the model has no non-periodic source: no one-shot movement to trigger")
        idx = self._chars(chars)
        self.u[idx] = -self.u[idx]
        self.pulse_left[idx] = self.maps.pulse_s

    # -- phase ---------------------------------------------------------------------------------

    def _sigma(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-character Sigma entries (n,), (n,): z = (y * s_y, y' * s_v)."""
        m = self.maps
        s_y = np.full(self.n_chars, 1.0 / m.amp_y)
        s_v = -(m.w0_ref / m.amp_v) / self.w0
        return s_y, s_v

    def scaled_state(self) -> np.ndarray:
        """z = Sigma y of the periodic oscillators (n_chars, J_p, 2); unit circle on the limit cycle."""
        if self._sigma_of is not self.w0:  # w0 is replaced, never written in place (_update_morph)
            m = self.maps
            sigma = np.empty((self.n_chars, 1, 2))
            sigma[:, 0, 0] = 1.0 / m.amp_y
            np.divide(-(m.w0_ref / m.amp_v), self.w0, out=sigma[:, 0, 1])
            self._sigma_z, self._sigma_of = sigma, self.w0
        return self.state[:, :self.Jp] * self._sigma_z

    @property
    def oscillator_phases(self) -> np.ndarray:
        """Phase of every periodic oscillator (n_chars, J_p) [rad] in [0, 2 pi)."""
        z = self.scaled_state()
        return np.mod(np.arctan2(z[..., 1], z[..., 0]), TWO_PI)

    @property
    def phase(self) -> np.ndarray:
        """Gait phase per character (n_chars,) [rad] in [0, 2 pi): the phase of periodic oscillator 0.
        Phase 0 is source sample 0, i.e. frame 0 of the learned cycle."""
        return self.oscillator_phases[:, 0]

    @property
    def one_shot_state(self) -> np.ndarray:
        """Point-attractor value y in [0, 1] per character (n_chars,) (zeros without a one-shot source)."""
        return self.state[:, self.Jp, 0] if self.has_one_shot else np.zeros(self.n_chars)

    def reset_phase(self, mask, phase) -> None:
        """Put every periodic oscillator of the selected characters (bool mask (n,) or indices) on the
        limit cycle at gait phase ``phase`` [rad] (scalar or per selected character), e.g. at heel strike."""
        idx = self._chars(mask)
        ph = np.broadcast_to(np.asarray(phase, dtype=float), (len(idx),))
        m = self.maps
        y = m.amp_y * np.cos(ph)
        yd = -(m.amp_v * self.w0[idx] / m.w0_ref) * np.sin(ph)
        self.state[idx, :self.Jp, 0] = y[:, None]
        self.state[idx, :self.Jp, 1] = yd[:, None]

    def entrain(self, mask, phase, gain: float = 1.0) -> None:
        """Pull the selected characters' oscillators towards gait phase ``phase`` [rad] (scalar or per
        selected character) by the fraction ``gain`` of the wrapped phase error, keeping each
        oscillator's radius (gain 1: a phase reset that keeps amplitudes; smaller: entrainment)."""
        idx = self._chars(mask)
        ph = np.asarray(phase, dtype=float)
        if ph.shape != idx.shape:
            ph = np.broadcast_to(ph, idx.shape)
        z_all = self.scaled_state()  # once for the phase and the rotation (the walker's touch-down path)
        now = np.mod(np.arctan2(z_all[idx, 0, 1], z_all[idx, 0, 0]), TWO_PI)  # self.phase[idx]
        d = gain * wrap(ph - now)  # (n_sel,)
        s_y, s_v = self._sigma()
        z = z_all[idx]  # (n_sel, Jp, 2)
        c, s_ = np.cos(d)[:, None], np.sin(d)[:, None]
        zx, zy = c * z[..., 0] - s_ * z[..., 1], s_ * z[..., 0] + c * z[..., 1]
        self.state[idx, :self.Jp, 0] = zx / s_y[idx, None]
        self.state[idx, :self.Jp, 1] = zy / s_v[idx, None]

    @property
    def phase01(self) -> np.ndarray:
        """Gait phase per character (n_chars,) in [0, 1) (the physics references' convention)."""
        return self.phase / TWO_PI

    # -- the tick ------------------------------------------------------------------------------

    def _morph_inputs(self) -> bytes:
        """The inputs of :meth:`_update_morph` as one byte string (callers also write the arrays in
        place, so a copy is compared, not a flag)."""
        return b"".join((self.style_weights.tobytes(), self.amplitude.tobytes(), self.speed.tobytes(),
                         self.omega_offset.tobytes()))

    def _update_morph(self) -> None:
        self._morph_seen = self._morph_inputs()
        D, Jp, K = self._D, self.Jp, len(self.style_names)
        flat = np.matmul(self.style_weights, self._morph_flat, out=self._morph_buf)  # (n, D + 2 D Jp)
        self.m = flat[:, :D]
        self.w = flat[:, D:D + D * Jp].reshape(-1, Jp, D)  # (n, Jp, D)
        self.phi_units = flat[:, D + D * Jp:].reshape(-1, Jp, D)  # rotation angles [rad * _phi_scale]
        if (self.amplitude != 1.0).any():
            self.w *= self.amplitude[:, None, None]
        period = self.style_weights @ self._periods
        self.w0 = self.maps.w0_for_period(period) * self.speed
        self.w0_nominal = self.w0  # before the following offset
        if self.omega_offset.any():
            self.w0 = np.maximum(self.w0 + self.omega_offset, 0.2 * self.w0)
        self.zeta = self.maps.zeta(self.w0)

    def _field(self, s: np.ndarray, t: float | None = None) -> np.ndarray:
        """Time derivative of the whole state (n, n_osc, 2): eq. 4.2/4.8/4.9 for the periodic rows,
        eq. 4.3 plus the trigger pulse for the point-attractor row; plus the diffusive Osc1 coupling
        between characters and the external drive (:meth:`_osc1_coupling`) when set."""
        Jp = self.Jp
        out = np.empty_like(s)
        out[:, :Jp] = vdp_field(s[:, :Jp], self.zeta[:, None], self.maps.a, self.w0[:, None],
                                k=self.coupling_k[:, None], v=self.noise[:, :Jp])
        if self._lap is not None or self._drive_fn is not None:
            self._osc1_coupling(s, out, self.t if t is None else t)
        if self.has_one_shot:
            out[:, Jp, 0] = point_attractor_field(s[:, Jp, 0], self.u, self._pulse)
            out[:, Jp, 1] = 0.0
        return out

    def step(self) -> np.ndarray:
        """Advance one tick (dt): morph, oscillators (RK4), maps, synthesis. Returns angles (n_chars, D) [rad]."""
        if self._morph_inputs() != self._morph_seen:  # unchanged inputs give the same morph: skip its ~15 calls
            self._update_morph()
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            if self.has_one_shot:
                if self.pulse_left.any():  # a trigger pulse is under way
                    frac = np.clip(self.pulse_left / h, 0.0, 1.0)
                    self._pulse = np.sign(self.u) * self.maps.pulse_amp * frac
                    self.pulse_left = np.maximum(self.pulse_left - h, 0.0)
                elif self._pulse.any():
                    self._pulse = np.zeros(self.n_chars)
            if self.n_chars <= SCALAR_MAX_CHARS and self._lap is None and self._drive_fn is None:
                self.state = self._rk4_scalar(h)
                continue
            s = self.state
            t0 = self.t + _ * h
            self._sig = self._sigma()
            k1 = self._field(s, t0)
            k2 = self._field(s + (0.5 * h) * k1, t0 + 0.5 * h)
            k3 = self._field(s + (0.5 * h) * k2, t0 + 0.5 * h)
            k4 = self._field(s + h * k3, t0 + h)
            s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if self.has_one_shot:
                s[:, self.Jp, 0] = np.clip(s[:, self.Jp, 0], 0.0, 1.0)
            self.state = s
        self.t += self.dt
        self._prev_angles = self.angles
        self.angles = self._synthesize()
        return self.angles

    def _rk4_scalar(self, h: float) -> np.ndarray:
        """The RK4 step of :meth:`_field` (no inter-character coupling or drive) in plain floats,
        one character at a time, for a few characters: a physics walker's single character would
        otherwise pay ~40 numpy calls per stage on arrays of four oscillators (~130 us per step,
        against ~20 us here). Same expressions in the same order as the array path (tested equal)."""
        Jp, a = self.Jp, float(self.maps.a)
        state = self.state.tolist()
        zeta, w0, kk, noise = self.zeta.tolist(), self.w0.tolist(), self.coupling_k.tolist(), self.noise.tolist()
        u, pulse = self.u.tolist(), self._pulse.tolist()
        h2, h6 = 0.5 * h, h / 6.0
        out = []
        for c in range(self.n_chars):
            ze, w2, k, v = zeta[c], w0[c] * w0[c], kk[c], noise[c]
            rows = state[c]
            y0 = [r[0] for r in rows[:Jp]]
            d0 = [r[1] for r in rows[:Jp]]

            def acc(y, d):
                total = sum(d)
                if k:
                    return [-ze * (y[j] * y[j] - a) * d[j] - w2 * y[j] - v[j] + k * (total - Jp * d[j])
                            for j in range(Jp)]
                return [-ze * (y[j] * y[j] - a) * d[j] - w2 * y[j] - v[j] for j in range(Jp)]

            a1 = acc(y0, d0)
            y2 = [y0[j] + h2 * d0[j] for j in range(Jp)]
            d2 = [d0[j] + h2 * a1[j] for j in range(Jp)]
            a2 = acc(y2, d2)
            y3 = [y0[j] + h2 * d2[j] for j in range(Jp)]
            d3 = [d0[j] + h2 * a2[j] for j in range(Jp)]
            a3 = acc(y3, d3)
            y4 = [y0[j] + h * d3[j] for j in range(Jp)]
            d4 = [d0[j] + h * a3[j] for j in range(Jp)]
            a4 = acc(y4, d4)
            new = [[y0[j] + h6 * (d0[j] + 2.0 * d2[j] + 2.0 * d3[j] + d4[j]),
                    d0[j] + h6 * (a1[j] + 2.0 * a2[j] + 2.0 * a3[j] + a4[j])] for j in range(Jp)]
            if self.has_one_shot:
                uc, pc = u[c], pulse[c]
                yo = rows[Jp][0]
                f1 = uc * yo * (1.0 - yo) + pc
                yb = yo + h2 * f1
                f2 = uc * yb * (1.0 - yb) + pc
                yb = yo + h2 * f2
                f3 = uc * yb * (1.0 - yb) + pc
                yb = yo + h * f3
                f4 = uc * yb * (1.0 - yb) + pc
                yo = yo + h6 * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
                new.append([min(max(yo, 0.0), 1.0), rows[Jp][1] + h6 * 0.0])
            out.append(new)
        return np.array(out)

    def _synthesize(self) -> np.ndarray:
        z = self.scaled_state()  # (n, Jp, 2)
        if self.evaluator == "table":
            x = self._synthesize_table(z)  # (n, D), a new array each tick
        else:
            c, s_ = np.cos(self.phi), np.sin(self.phi)  # (n, Jp, D)
            zx, zy = z[:, :, None, 0], z[:, :, None, 1]
            rot = np.stack([c * zx - s_ * zy, s_ * zx + c * zy], axis=-1)  # (n, Jp, D, 2)
            f = np.stack([svr_predict(self.maps.periodic[j], rot[:, j]) for j in range(self.Jp)], axis=1)
            np.multiply(self.w, f, out=f)
            x = self.m + f.sum(axis=1)  # (n, D)
        yo = self.state[:, self.Jp, 0] if self.has_one_shot else None
        if yo is not None and yo.any():  # a point attractor at rest (y = 0) adds nothing
            if self.evaluator == "table":
                fo = self._os_table.lookup(yo)
            else:
                fo = svr_predict(self.maps.one_shot, yo[:, None])
            if self._w_os_styles.any() or (self.one_shot_eta != 1.0).any():
                x += (fo - self._f_os0)[:, None] * self.one_shot_weights()
            else:
                x += (fo - self._f_os0)[:, None] * self._w_os[None, :]
        return x

    def _synthesize_table(self, z: np.ndarray) -> np.ndarray:
        """``m + sum_j w_j f_j(Rot(phi_j) z_j)`` (n, D) by the polar table: the oscillators' radii and
        angles in numpy, the lookup and the weighted sum compiled (controllers/cpg_kernel.py; equal to
        ``m + (w * _lookup_table(z)).sum(1)``, the numpy specification, bit for bit)."""
        tab = self._table
        M = tab.n_theta
        r = np.sqrt(z[..., 0] ** 2 + z[..., 1] ** 2)  # (n, Jp)
        thu = np.arctan2(z[..., 1], z[..., 0]) * (M / TWO_PI) + self._angle_offset  # (n, Jp), > 0 after phi
        return cpg_kernel.lookup_synthesize(r, thu, self.phi_units, self._cells, M, tab.n_r, tab.r_max,
                                            (tab.n_r - 1) / tab.r_max, self.w, self.m)

    def _lookup_table(self, z: np.ndarray) -> np.ndarray:
        """f_j(Rot(phi_cij) z_cj) for all (c, i, j) by bilinear lookup in the polar table: the numpy
        specification of the compiled :meth:`_synthesize_table` (tests/test_cpg.py holds them equal).

        The table stores per cell the value and its angular increment as one complex number
        (real, imag), so each of the two radial rows needs one gather. Work buffers of shape
        (n, Jp, D) are reused across ticks (large temporaries would be re-mapped by the allocator
        every tick, which costs more than the arithmetic)."""
        tab = self._table
        M = tab.n_theta
        U, IU, H, A, B, LO, HI = self._buf
        r = np.sqrt(z[..., 0] ** 2 + z[..., 1] ** 2)  # (n, Jp)
        rr = np.minimum(r, tab.r_max) * ((tab.n_r - 1) / tab.r_max)
        kr = np.minimum(rr.astype(np.int64), tab.n_r - 2)
        g = (rr - kr)[:, :, None]  # (n, Jp, 1) radial fraction
        thu = np.arctan2(z[..., 1], z[..., 0]) * (M / TWO_PI) + self._angle_offset  # (n, Jp), > 0 after phi
        np.add(thu[:, :, None], self.phi_units, out=U)  # (n, Jp, D) angle in table units, positive
        np.copyto(IU, U, casting="unsafe")  # truncation = floor (U > 0)
        np.subtract(U, IU, out=H)  # angular fraction
        np.bitwise_and(IU, M - 1, out=IU)  # wrap (M is a power of two)
        np.add(IU, self._src_off + (kr * M)[:, :, None], out=IU)
        np.take(self._cells, IU, out=A)  # row k
        np.add(IU, M, out=IU)
        np.take(self._cells, IU, out=B)  # row k + 1
        np.multiply(H, A.imag, out=LO)
        np.add(LO, A.real, out=LO)
        np.multiply(H, B.imag, out=HI)
        np.add(HI, B.real, out=HI)
        np.subtract(HI, LO, out=HI)
        np.multiply(HI, g, out=HI)
        np.add(HI, LO, out=HI)
        return HI

    # -- many characters: Osc1 coupling, external drive, following (SEED-DIGEST sec. 8) --------

    def set_coupling(self, graph=None, *, check: bool = True, context: str = "SynergyCPG",
                     region: float = 1.5):
        """Couple the characters through their slowest oscillator (Osc1, periodic oscillator 0) by
        diffusive coupling ``z_i' = f(z_i) + sum_j K_ij (z_j - z_i)`` (thesis eq. 2.13).

        graph: a :class:`~synergait.controllers.coupling.CouplingGraph` of ``n_chars`` characters
        or a gain matrix (n, n) (``K[i, j]`` = pull of i towards j; a leader's row is zero);
        None switches the coupling off. Above 64 characters the Laplacian is kept sparse.
        The coupling acts in the Sigma-scaled phase plane z = Sigma y (unit circle on the limit
        cycle), the coordinates in which the Van der Pol cycle is circular; in y it is
        ``y' += (sum_j K_ij (z_j - z_i))_0 / s_y``, ``y'' += (...)_1 / s_v``.

        check: certify the graph first (:func:`contraction.check` with the Osc1 bound of
        :meth:`osc1_jacobian_bound` over the box ``[-region, region]^2``) and warn with
        :class:`~synergait.controllers.contraction.ContractionWarning` when it is violated.
        Returns the certificate (None without check or graph); also kept in ``osc1_certificate``.
        """
        from . import contraction
        from .coupling import CouplingGraph, from_adjacency

        if graph is None:
            self._lap, self.coupling_graph, self.osc1_certificate = None, None, None
            return None
        if not isinstance(graph, CouplingGraph):
            graph = from_adjacency(graph, source="SynergyCPG.set_coupling gains")
        if graph.n != self.n_chars:
            raise CPGError(f"coupling graph {graph.name!r} has {graph.n} characters, the CPG has {self.n_chars}")
        lap = graph.laplacian
        if self.n_chars > 64:  # large crowds: sparse matrix-vector product per RK4 stage
            from scipy import sparse

            lap = sparse.csr_matrix(lap)
        self._lap = lap
        self.coupling_graph = graph
        cert = None
        if check:
            c = self.osc1_jacobian_bound(region).value
            cert = contraction.check(graph, context, jacobian_bound=c, stacklevel=3)
        self.osc1_certificate = cert
        return cert

    def osc1_jacobian_bound(self, region: float = 1.5, w0: float | None = None):
        """sup of lambda_max of the symmetric Jacobian of the uncoupled Van der Pol Osc1 in the
        scaled coordinates z = Sigma y over the box ``[-region, region]^2`` (the limit cycle is the
        unit circle), computed numerically by :func:`contraction.symmetric_jacobian_bound` at the
        largest eigenfrequency of the characters (the bound grows with w0: zeta = eps w0 / a).
        The within-character velocity coupling (eq. 4.9) is left out (its own term is damping)."""
        from .contraction import symmetric_jacobian_bound

        w = float(np.max(self.w0)) if w0 is None else float(w0)
        key = ("vdp_osc1", round(w, 9), float(region), self.maps.eps, self.maps.a, self.maps.amp_y, self.maps.amp_v)
        if key not in _BOUND_CACHE:
            m = self.maps
            zeta, a = float(m.zeta(w)), m.a
            s_y, s_v = 1.0 / m.amp_y, -(m.w0_ref / m.amp_v) / w

            def jac(z):  # the optimiser is unconstrained: states are clipped to the box (bounded region)
                z = np.clip(z, -region, region)
                y, yd = z[..., 0] / s_y, z[..., 1] / s_v
                j = np.zeros(z.shape[:-1] + (2, 2))
                j[..., 0, 1] = s_y / s_v
                j[..., 1, 0] = (s_v / s_y) * (-2.0 * zeta * y * yd - w * w)
                j[..., 1, 1] = -zeta * (y * y - a)
                return j

            _BOUND_CACHE[key] = symmetric_jacobian_bound(jac, [-region, -region], [region, region], n_grid=61,
                                                         n_starts=3)
        return _BOUND_CACHE[key]

    def set_drive(self, phase_fn=None, gain=0.0, chars=None) -> None:
        """An external periodic signal (music) pulling Osc1 of the selected characters:
        ``z_i' += gain_i (u(t) - z_i)`` with ``u = (cos theta(t), sin theta(t))`` on the unit circle,
        i.e. a leader of fixed amplitude (eq. 2.33 with the leader's state given).
        phase_fn(t) -> theta [rad], scalar or (n_chars,); None switches the drive off.
        gain [1/s]: scalar or (n_sel,), the leader gain alpha of the selected characters."""
        if phase_fn is None:
            self._drive_fn = None
            self.drive_gain[:] = 0.0
            return
        idx = self._chars(chars)
        self._drive_fn = phase_fn
        self.drive_gain[idx] = np.broadcast_to(np.asarray(gain, dtype=float), (len(idx),))

    def set_omega_offset(self, offset, chars=None) -> None:
        """Offset [rad/s] added to the eigenfrequency of the selected characters (w0 = speed * w0(style)
        + offset, floored at 0.2 of the offset-free value)."""
        idx = self._chars(chars)
        self.omega_offset[idx] = np.broadcast_to(np.asarray(offset, dtype=float), (len(idx),))
        self._update_morph()

    def set_following(self, distance, m, chars=None, max_rel: float = 0.3) -> np.ndarray:
        """Distance-frequency following (eq. 2.36 / 2.44): ``w = w0 + m d`` for the selected
        characters, d [m] the signed distance of the leader ahead (minus the wanted gap), m
        [rad/(s m)] (> 0 contracts onto the leader's position). The offset ``m d`` is clipped to
        ``+-max_rel`` times the offset-free eigenfrequency. Returns the offsets (n_sel,) [rad/s]."""
        idx = self._chars(chars)
        d = np.broadcast_to(np.asarray(distance, dtype=float), (len(idx),))
        base = self.w0_nominal[idx]
        off = np.clip(np.asarray(m, dtype=float) * d, -max_rel * base, max_rel * base)
        self.set_omega_offset(off, idx)
        return off

    def set_following_sigmoid(self, distance, gamma: float, slow: float = 0.8, fast: float = 1.25,
                              d0: float = 0.0, chars=None) -> np.ndarray:
        """Sigmoid distance control (eq. 5.5 / 5.6, "father and son"): ``eta = 1 / (1 + exp(-gamma
        (d - d0)))`` morphs the eigenfrequency between ``slow`` and ``fast`` times the offset-free
        w0 of the selected characters. Returns the offsets (n_sel,) [rad/s]."""
        idx = self._chars(chars)
        d = np.broadcast_to(np.asarray(distance, dtype=float), (len(idx),))
        eta = 0.5 * (1.0 + np.tanh(0.5 * float(gamma) * (d - d0)))
        off = (slow + (fast - slow) * eta - 1.0) * self.w0_nominal[idx]
        self.set_omega_offset(off, idx)
        return off

    def set_amplitude(self, factor, chars=None) -> None:
        """Factor on the synthesis weights w (step size: the movement about the means m grows or
        shrinks) for the selected characters; 1 = the style's own amplitude."""
        idx = self._chars(chars)
        f = np.broadcast_to(np.asarray(factor, dtype=float), (len(idx),))
        if np.any(f < 0):
            raise CPGError(f"amplitude factor must be >= 0, got {f.min()}")
        self.amplitude[idx] = f
        self._update_morph()

    def _osc1_coupling(self, s: np.ndarray, out: np.ndarray, t: float) -> None:
        """Add the diffusive Osc1 coupling and the drive to ``out`` (in place), vectorised: one
        (sparse) matrix product over the character axis."""
        s_y, s_v = self._sig if self._sig is not None else self._sigma()
        z = np.stack([s[:, 0, 0] * s_y, s[:, 0, 1] * s_v], axis=-1)  # (n, 2)
        dz = np.zeros_like(z) if self._lap is None else -np.asarray(self._lap @ z)  # (n, 2)
        if self._drive_fn is not None:
            th = np.broadcast_to(np.asarray(self._drive_fn(t), dtype=float), (self.n_chars,))
            g = self.drive_gain[:, None]
            dz = dz + g * (np.stack([np.cos(th), np.sin(th)], axis=-1) - z)
        out[:, 0, 0] += dz[:, 0] / s_y
        out[:, 0, 1] += dz[:, 1] / s_v

    # -- outputs -------------------------------------------------------------------------------

    @property
    def phi(self) -> np.ndarray:
        """Morphed rotation angles phi_cji = -2 pi tau_cij / N, array (n_chars, J_p, D) [rad] (source-major)."""
        return self.phi_units / self._phi_scale

    @property
    def angle_velocity(self) -> np.ndarray:
        """Finite-difference channel velocities over the last tick (n_chars, D) [rad/s]."""
        return (self.angles - self._prev_angles) / self.dt

    def hinge_targets(self) -> np.ndarray:
        """The current pose as humanoid hinge angles (n_chars, H) [rad], :data:`mocap.HINGES` order."""
        return kinematic.channels_to_hinges_fast(self.angles)

    @property
    def hinge_names(self) -> tuple[str, ...]:
        return mocap.HINGES

    @property
    def channels(self) -> tuple[str, ...]:
        return self.model.channels


def offline_reconstruction(model: SynergyModel, style: str, n_samples: int | None = None) -> np.ndarray:
    """The offline model of one style on its grid (n_samples, D) [rad]: ``m + sum_j w_j s_j(t - tau_j)``
    with fractional circular delays (Fourier shift) for periodic sources and linear-interpolated,
    zero-padded shifts for non-periodic ones."""
    st = model.style(style)
    N = model.n_samples
    n = N if n_samples is None else int(n_samples)
    D, J = st.weights.shape
    t = np.arange(n) * (N / n)  # sample positions on the source grid
    out = np.tile(st.means, (n, 1))
    k = np.fft.rfftfreq(N, d=1.0 / N)  # cycles per period
    for j in range(J):
        if not np.any(st.weights[:, j]):
            continue
        if model.source_periodic[j]:
            S = np.fft.rfft(model.sources[j])
            # s(t - tau) at positions t: sum_k S_k exp(2 pi i k (t - tau) / N)
            ph = np.exp(2j * np.pi * k[None, None, :] * (t[:, None, None] - st.delays[None, :, j, None]) / N)
            coef = S.copy()
            coef[1:] *= 2.0
            if N % 2 == 0:
                coef[-1] /= 2.0
            sig = np.real(np.einsum("tdk,k->td", ph, coef)) / N
        else:
            grid = np.arange(N)
            sig = np.stack([np.interp(t - st.delays[d, j], grid, model.sources[j], left=0.0, right=0.0)
                            for d in range(D)], axis=1)
        out = out + sig * st.weights[None, :, j]
    return out
