"""The synergy CPG as the physics walker's gait reference.

:class:`CPGReference` implements :class:`~synergait.controllers.reference.GaitReference` with the
targets of a running :class:`~synergait.controllers.cpg.SynergyCPG` (Van der Pol oscillators,
SVR phase-plane maps, synthesis, style morph, speed): the physics controller steps the CPG once
per control tick (:meth:`CPGReference.advance`) and resets its phase at foot contact
(:meth:`CPGReference.reset_phase`), so the pattern follows the body (Nakanishi et al. 2004).

The synergy model has joint channels only, no root trajectory: the pelvis attitude target
(:meth:`root_tilt`) and the feet's strike phases come from the style's clip (the CPG's phase 0 is
frame 0 of the learned cycle, so the clip's phases apply unchanged).
"""

from __future__ import annotations

import numpy as np

from synergait.angles import TWO_PI, wrap
from synergait.learning import mocap
from synergait.learning.synergy_model import SynergyModel

from . import kinematic
from .cpg import SynergyCPG
from .reference import ClipReference, GaitReference, GaitReferenceError, table_lookup, strike_alignment

# How a refitted style (a looping clip from outside the shipped set) is fed to the physics walker, whose one
# gain set was tuned on the shipped styles (cycles of 1.23-1.27 s, the shipped walk's leg pattern). Measured
# with `synergait play --physics --clip PATH --seconds 30 --json` on tests/data/clips and tests/data/bvh:
# in their own pose and timing the walks among them fell after 0.9-3.9 s (the Mixamo walk after 21 s);
# the shipped walk's targets played on each clip's own timing and foot strikes walked 30 s for all but
# stealthy_walk (4 s cycles); the leg joints (knee, ankle, hip yaw) carry most of the difference, a clamp
# of each joint to the shipped styles' ranges does not help. So a refitted style is played inside the
# range of gaits the gains know:
#: cycle duration [s] of a refitted style, clamped to this range (zombie_walk 1.68 s -> 1.4 s; stealthy_walk
#: 4.0 s -> 1.4 s: steps of 2 s let the body fall before the swing foot lands)
REFIT_PERIOD_S = (0.9, 1.4)
#: the refitted style's targets, pelvis attitude and start velocity are blended in hinge space with the
#: shipped ``walk`` style's limit cycle (shifted onto the refitted style's foot strikes) at this weight of
#: the home style for a clip inside REFIT_PERIOD_S, more for a clip whose cadence was clamped
#: (:func:`refit_home_weight`); the clip's cadence, speed, strike timing and up to 20 % of its pose stay.
#: 0.8 with the session-6 gains (nm2-e48): 18 of 18 30 s rollouts of the six outside walks stand (seed 0 and
#: two seeds with 0.05 rad/s init noise); at 0.75 zombie_walk fell at 8.7 s (seed 0)
REFIT_HOME_STYLE = "walk"
REFIT_HOME_WEIGHT = 0.8
#: a refitted style starts this many cycles after its right foot's strike (the shipped walk starts there:
#: strike 0.94, start phase 0), not at the clip's frame 0, which may lie just before a touch-down
START_AFTER_STRIKE = 0.06



def default_model_path():
    from synergait.paths import DATA_DIR

    return DATA_DIR / "synergy_model.npz"


def load_default_model() -> SynergyModel:
    """The shipped synergy model with CPG maps (see synergait/data/README.md for the command)."""
    path = default_model_path()
    if not path.is_file():
        raise GaitReferenceError(f"{path}: the shipped synergy model is missing (rebuild it with the command in "
                             f"synergait/data/README.md)")
    return SynergyModel.load(path, expect_channels=mocap.CHANNELS)


class CPGReference(GaitReference):
    """Gait targets from the synergy CPG.

    model: a SynergyModel with CPG maps in its extras (default: the shipped one).
    style: the style to walk in. styles: the morphable styles (default: every periodic style).
    table_size: samples per cycle of the static limit-cycle table behind :meth:`sample`.
    clip: the style's looping clip when it is not a shipped gait (a user's BVH loop refitted as a
        style); its spline gives the pelvis attitude and the strike phases.
    align_strikes: shift every other style in time so that its foot strikes fall on this style's
        (:func:`reference.strike_alignment`); the walker resets the phase to this style's strikes.
    clip: the style's clip (pelvis attitude, strike phases, speed, turn rate); default the shipped
        clip of that name (a refitted clip's style: :func:`refit_style`).
    home, home_weight: blend every target and the pelvis attitude in hinge space with the limit cycle
        of the model's style ``home`` at weight ``home_weight`` in [0, 1) (shifted onto this style's
        foot strikes); :func:`walker_reference` uses it for refitted styles.
    start_phase: the gait phase the physics walker starts at when it is given none (0 for the shipped
        styles; a refitted style's right strike + ``START_AFTER_STRIKE``).
    """

    live = True

    def __init__(self, model: SynergyModel | None = None, style: str = "walk", styles=None, table_size: int = 512,
                 coupling_k: float = 1.0, cpg_every: int = 10, align_strikes: bool = True,
                 clip: mocap.Clip | None = None, home: str | None = None, home_weight: float = 0.0):
        self.model = load_default_model() if model is None else model
        if style not in self.model.styles or not self.model.styles[style].periodic:
            periodic = [s.name for s in self.model.styles.values() if s.periodic]
            raise GaitReferenceError(f"style {style!r} is not a periodic style of the model (styles: {', '.join(periodic)})")
        self.style = style
        self.styles = tuple(styles) if styles is not None else tuple(
            s.name for s in self.model.styles.values() if s.periodic)
        self.coupling_k = coupling_k
        if cpg_every < 1:
            raise GaitReferenceError(f"cpg_every must be >= 1, got {cpg_every}")
        self.cpg_every = int(cpg_every)
        self.name = f"cpg:{style}"
        self.period_s = float(self.model.style(style).period_s)
        self.hinges = mocap.HINGES
        if clip is not None:
            self._clip_ref = ClipReference(clip)
        else:
            self._clip_ref = ClipReference(mocap.shipped_clip(style)) if style in mocap.SHIPPED_GAITS else None
        if self._clip_ref is None:
            raise GaitReferenceError(f"style {style!r}: the physics walker needs the style's clip (clip=) for the "
                                 f"pelvis attitude and strike phases (shipped gaits: {', '.join(mocap.SHIPPED_GAITS)})")
        self.strike_phase = dict(self._clip_ref.strike_phase)
        self.clip_period_s = float(self._clip_ref.period_s)  # the clip's own cycle [s] (period_s: the style's)
        self.clip_speed_mps = self.speed_mps = float(self._clip_ref.speed_mps)
        self.clip_path_speed_mps = self.path_speed_mps = float(self._clip_ref.path_speed_mps)
        self.yaw_rate = float(self._clip_ref.yaw_rate)  # heading rate of the style [rad/s]
        self._style_rates: dict = {}
        self.style_phase_shift = strike_alignment(self.strike_phase, style, self.styles) if align_strikes else {}
        # static table on the limit cycle: one CPG "character" per table phase, synthesized once
        grid = np.arange(table_size + 1) / table_size
        table_cpg = SynergyCPG(self.model, n_chars=len(grid), dt=self.period_s / table_size, styles=self.styles,
                               style=style, coupling_k=coupling_k, phase0=TWO_PI * grid,
                               style_phase_shift=self.style_phase_shift)
        q = table_cpg.hinge_targets()  # (N+1, H)
        q = np.unwrap(q, axis=0)
        self._q = q
        self._qd = np.gradient(q, grid, axis=0) / self.period_s
        self._grid_n = table_size
        # the walker's feature table on the clip reference's grid, the CPG's targets in the q columns
        feats = self._clip_ref._features.copy()
        n_feat = feats.shape[0] - 1
        feats[:, :len(self.hinges)] = self.sample(np.arange(n_feat + 1) / n_feat)[0]
        self._features = feats
        self.start_phase = 0.0 if style in mocap.SHIPPED_GAITS else float(
            (self.strike_phase["right"] + START_AFTER_STRIKE) % 1.0)
        self.home, self.home_weight = None, 0.0
        if home is not None and home_weight:
            self._blend_home(home, float(home_weight))
        self.cpg: SynergyCPG | None = None
        self._prev_q = None

    def _blend_home(self, home: str, weight: float) -> None:
        """Blend the static tables with style ``home``'s limit cycle (its clip's pelvis attitude) at
        ``weight``; :meth:`advance` blends the live targets with the same table."""
        if not 0.0 <= weight < 1.0:
            raise GaitReferenceError(f"home_weight {weight}: expected a number in [0, 1)")
        if home not in self.model.styles or not self.model.styles[home].periodic:
            raise GaitReferenceError(f"home style {home!r} is not a periodic style of the model")
        shift = strike_alignment(self.strike_phase, self.style, (home,)).get(home, 0.0)
        other = CPGReference(model=self.model, style=home, styles=(home,), table_size=self._grid_n)
        grid = np.arange(self._grid_n + 1) / self._grid_n
        hq, hqd = other.sample(grid - shift)  # the home style at this style's phase
        self._q_own, self._qd_own = self._q, self._qd
        self._q_home, self._qd_home = hq, hqd
        self._q = (1.0 - weight) * self._q + weight * hq
        self._qd = (1.0 - weight) * self._qd + weight * hqd
        n_feat = self._features.shape[0] - 1
        fgrid = np.arange(n_feat + 1) / n_feat
        self._features = (1.0 - weight) * self._features + weight * table_lookup(other._features, fgrid - shift)
        self.home, self.home_weight = home, weight
        self._home_ref, self._home_shift = other, float(shift)
        # the speeds the blended motion carries, as root_velocity blends them: the walker's speed commands,
        # stride and cadence scale from these (the clip's own, 1.6-3.6 m/s for a run, is out of its reach)
        self.speed_mps = (1.0 - weight) * self.clip_speed_mps + weight * other.speed_mps
        self.path_speed_mps = (1.0 - weight) * self.clip_path_speed_mps + weight * other.path_speed_mps
        # the home style's amplitude-0 pose (its means), near its unwrapped table: the live blend scales the
        # home cycle about it by the CPG's amplitude, so that a stride or a stop's fade moves the whole target
        rest = kinematic.channels_to_hinges_fast(np.asarray(self.model.style(home).means, dtype=float)[None])[0]
        centre = hq.mean(axis=0)
        self._q_home_rest = centre + wrap(rest - centre)

    def style_reference(self, name: str) -> "CPGReference":
        """This model's CPG reference of another morphable style (its limit-cycle table; for the
        walker's hinge-space style blend)."""
        return CPGReference(model=self.model, style=name, styles=(name,))

    def style_yaw_rate(self, name: str) -> float:
        """Heading rate [rad/s] of style ``name`` (its clip's turn per cycle; 0 without a clip)."""
        if name == self.style:
            return self.yaw_rate
        if name not in self._style_rates:
            self._style_rates[name] = (ClipReference(mocap.shipped_clip(name)).yaw_rate
                                       if name in mocap.SHIPPED_GAITS else 0.0)
        return self._style_rates[name]

    # -- GaitReference -----------------------------------------------------------------------

    def sample(self, phase):
        """(q_ref, qd_ref) on the CPG's limit cycle at ``phase`` in [0, 1) (linear interpolation)."""
        i, f = self._grid_cell(phase)
        return self._q[i] * (1 - f) + self._q[i + 1] * f, self._qd[i] * (1 - f) + self._qd[i + 1] * f

    def _grid_cell(self, phase):
        """Cell index and fraction (..., 1) of ``phase`` on the limit-cycle tables' grid."""
        p = np.mod(np.asarray(phase, dtype=float), 1.0) * self._grid_n
        i = np.minimum(p.astype(int), self._grid_n - 1)
        return i, (p - i)[..., None]

    def _own_sample(self, phase):
        """The CPG's own limit cycle at ``phase`` (before any home blend; the live CPG's states)."""
        if self.home is None:  # sample()'s q without its qd (the touch-down path)
            i, f = self._grid_cell(phase)
            return self._q[i] * (1 - f) + self._q[i + 1] * f
        return table_lookup(self._q_own, phase)

    def features(self, phase: float) -> np.ndarray:
        """The walker's per-tick row (see ClipReference.features): the CPG's limit-cycle targets in
        place of the clip's; the pelvis attitude and COM offsets stay the clip's (the model has no
        root channels). One table lookup."""
        return ClipReference.features(self, phase)

    def root_velocity(self, phase):
        """Root velocity (forward, left, up) [m/s] in the heading frame (the walker's start state): the
        clip's, blended with the home style's like the targets."""
        v = self._clip_ref.root_velocity(phase)
        if self.home is None:
            return v
        a = self.home_weight
        return (1.0 - a) * v + a * self._home_ref.root_velocity(np.asarray(phase) - self._home_shift)

    def root_tilt(self, phase):
        if self._clip_ref is None:
            return super().root_tilt(phase)
        return self._clip_ref.root_tilt(phase)

    def root_yaw(self, phase):
        if self._clip_ref is None:
            return super().root_yaw(phase)
        return self._clip_ref.root_yaw(phase)

    # -- live use by the physics controller --------------------------------------------------

    def begin(self, n_characters: int, dt: float, phase01=0.0) -> None:
        """Start one CPG character per physics character; :meth:`advance` is called every ``dt`` [s]
        (the control period). The oscillators are integrated every ``cpg_every`` calls (RK4 at
        ``cpg_every * dt``: 100 ms at the walker's 10 ms, w0 dt = 0.5 rad for walk, inside RK4's
        accuracy), one integration step ahead of the control clock, and the targets are interpolated
        linearly between the two CPG samples around the present tick. Multi-rate because one
        character's CPG step (oscillators, maps, synthesis, hinge conversion) costs ~100 us in
        isolation and ~170 us between physics steps (cold caches), a third of the balance
        controller's whole tick: every 10th tick keeps the controller within a quarter of the
        physics time (tracking RMSE 0.136 rad at 8 and at 10)."""
        every = self.cpg_every
        self.cpg = SynergyCPG(self.model, n_chars=n_characters, dt=dt * every, styles=self.styles,
                              style=self.style, coupling_k=self.coupling_k,
                              phase0=TWO_PI * np.asarray(phase01, dtype=float),
                              style_phase_shift=self.style_phase_shift)
        self._dt = float(dt)
        self._k = 0  # control ticks since the sample ``a``
        self._k_now = 0
        self._qa = self.cpg.hinge_targets().copy()  # (n, H) CPG sample at the interval's start
        self._pa = self.cpg.phase01.copy()  # (n,)
        self._speed = self.cpg.speed.copy()
        self._held = np.zeros(n_characters, dtype=bool)  # characters frozen by hold()
        self._any_held = False
        self._q_out = self._qa
        self._p_out = self._pa
        self._step_ahead()

    def _step_ahead(self) -> None:
        """Integrate the CPG one step: the sample ``b`` at the interval's end."""
        self.cpg.step()
        self._qb = self.cpg.hinge_targets()  # new arrays each call
        self._pb = self.cpg.phase01
        self._differences()

    def _differences(self) -> None:
        # hinge angles are unwrapped Euler angles: differences on the circle
        self._dq = wrap(self._qb - self._qa)
        self._dp = (self._pb - self._pa + 0.5) % 1.0 - 0.5
        self._qd_live = self._dq / self.cpg.dt

    def _rate(self) -> np.ndarray:
        """Gait phase rate (n,) [cycles/s] of each character's CPG."""
        return self.cpg.w0 / TWO_PI

    def advance(self):
        """One control tick. Returns (q_ref (n, H) [rad], qd_ref (n, H) [rad/s], phase01 (n,))."""
        every = self.cpg_every
        if self._k == every:  # the interval is used up: b becomes a, integrate the next b
            self._qa, self._pa = self._qb, self._pb
            self._step_ahead()
            self._k = 0
        k = self._k
        self._k_now = k
        self._k += 1
        if k == 0:
            q, qd, p = self._qa, self._qd_live, self._pa
        else:
            f = k / every
            q, qd, p = self._qa + f * self._dq, self._qd_live, (self._pa + f * self._dp) % 1.0
        if self.home is not None:  # hinge-space blend with the home style's cycle at the same phase, at the
            a = self.home_weight  # CPG's amplitude about its rest pose (a faded stop stands still)
            hq, hqd = table_lookup(self._q_home, p), table_lookup(self._qd_home, p)
            amp = self.cpg.amplitude
            if (amp != 1.0).any():
                rest = self._q_home_rest
                hq, hqd = rest + amp[:, None] * (hq - rest), amp[:, None] * hqd
            q = (1.0 - a) * q + a * hq
            qd = (1.0 - a) * qd + a * hqd
        if self._any_held:  # frozen characters keep the pose and phase they were held at
            held = self._held
            q, qd, p = q.copy(), qd.copy(), p.copy()
            q[held], qd[held], p[held] = self._q_out[held], 0.0, self._p_out[held]
        self._q_out, self._p_out = q, p
        return q, qd, p

    def hold(self, chars) -> None:
        """Freeze the selected characters' targets and phase at their last values until the next
        :meth:`reset_phase` (the walker waits for a late touch-down); costs nothing per tick."""
        self._held[chars] = True
        self._any_held = bool(self._held.any())

    def reset_phase(self, chars, phase01) -> None:
        """Put the selected characters' oscillators at gait phase ``phase01`` in [0, 1) now (foot
        contact), keeping their amplitudes; takes effect from the next :meth:`advance`.
        chars: index array or bool mask (n,)."""
        cpg = self.cpg
        idx = np.arange(cpg.n_chars)[chars]
        every, k = self.cpg_every, self._k_now
        rate = self._rate()[idx]
        p = np.asarray(phase01, dtype=float)
        p_b = np.mod(p + rate * (every - k) * self._dt, 1.0)  # where the CPG sample b must be
        cpg.entrain(idx, TWO_PI * p_b, gain=1.0)
        cpg.angles = cpg._synthesize()  # the pose at the entrained state, without a time step
        self._qb[idx] = cpg.hinge_targets()[idx]
        self._pb[idx] = p_b
        p_a = np.mod(p - rate * k * self._dt, 1.0)  # sample a on the limit cycle
        self._qa[idx] = self._own_sample(p_a)
        self._pa[idx] = p_a
        self._differences()
        self._held[idx] = False
        self._any_held = bool(self._held.any())

    def set_speed(self, factor, chars=None) -> None:
        """Cadence factor through the eigenfrequency (eq. 5.5); no work when nothing changes
        (the walker calls this every tick)."""
        if chars is None and np.shape(factor) == self._speed.shape and not (factor != self._speed).any():
            return
        self.cpg.set_speed(factor, chars)
        self._speed = self.cpg.speed.copy()

    def set_style_weights(self, weights, chars=None) -> None:
        """Morph weights over ``self.styles`` per character (eq. 5.4)."""
        self.cpg.set_style_weights(weights, chars)


def refit_style(clip: mocap.Clip, model: SynergyModel | None = None) -> tuple[SynergyModel, str, float]:
    """A looping clip that is not a style of the model becomes one: its means, weights and delays are
    refitted to the model's fixed sources (:func:`synergait.learning.clip_styles.with_style`) and added
    as a periodic style. Returns (the model with the new style, the style's name, the refit's Q)."""
    from synergait.learning.clip_styles import with_style

    model = load_default_model() if model is None else model
    if not clip.loops:
        raise GaitReferenceError(f"clip {clip.name!r} ({clip.source or 'no file'}) is a one-shot clip; the walker "
                                 f"needs a looping clip")
    model, name, q, _ = with_style(model, clip)
    return model, name, float(q)


def walker_reference(model: SynergyModel, name: str, clip: mocap.Clip, clip_share: float | None = None) -> CPGReference:
    """The physics walker's CPG reference for the refitted style ``name`` of ``model`` (its clip
    ``clip``): the style's cycle duration clamped to ``REFIT_PERIOD_S`` (the CPG's eigenfrequency
    follows, eq. 5.5; the speed stays the clip's), its targets and pelvis attitude blended with the
    shipped ``REFIT_HOME_STYLE`` (weight :func:`refit_home_weight`, or ``1 - clip_share`` when the user
    chooses the share of the clip's own pose, in (0, 1]; 1: the clip alone), started after its right
    foot's strike."""
    from dataclasses import replace

    if clip_share is not None and not 0.0 < float(clip_share) <= 1.0:
        raise GaitReferenceError(f"clip share {clip_share}: expected a number in (0, 1]")
    st = model.style(name)
    period = float(np.clip(st.period_s, *REFIT_PERIOD_S))
    if period != st.period_s:
        model = replace(model, styles={**model.styles, name: replace(st, period_s=period)})
    home_weight = refit_home_weight(st.period_s, period) if clip_share is None else 1.0 - float(clip_share)
    return CPGReference(model=model, style=name, clip=clip, home=REFIT_HOME_STYLE, home_weight=home_weight)


def refit_home_weight(clip_period_s: float, period_s: float) -> float:
    """Weight of the home style in a refitted style played at ``period_s`` [s] whose clip's cycle lasts
    ``clip_period_s`` [s]: ``1 - (1 - REFIT_HOME_WEIGHT) min(f, 1 / f)``, f = clip_period_s / period_s.
    The clip's share shrinks as 1 / f when its cycle is played f times faster (or slower), so that the
    joint velocities of the clip's share stay at most those of the clip itself (stealthy_walk, f = 2.86:
    0.93; zombie_walk, f = 1.2: 0.83; a clip inside REFIT_PERIOD_S: REFIT_HOME_WEIGHT)."""
    f = float(clip_period_s) / float(period_s)
    return 1.0 - (1.0 - REFIT_HOME_WEIGHT) * min(f, 1.0 / f)


def _walker_clip(clip: str, mapping=None, cycle: str | None = None, retarget: str = "feet") -> mocap.Clip:
    """A shipped clip or a clip file; a BVH file as ``play --physics --clip FILE.bvh`` reads it (``mapping``,
    ``cycle``, ``retarget`` as its options: by default the best gait loop, legs retargeted so the feet touch
    where the performer's do)."""
    if not str(clip).lower().endswith(".bvh"):
        return mocap.load_clip(clip)
    from synergait.learning.clips import resolve_clip

    return resolve_clip(clip, mapping=mapping, cycle=cycle, gait=True, retarget=retarget)


def make_reference(kind: str, clip: str = "walk", clip_share: float | None = None, *, mapping=None,
                   cycle: str | None = None, retarget: str = "feet") -> GaitReference:
    """The physics walker's gait reference by kind: ``"clip"`` (the clip's phase-indexed spline; a
    shipped name or a file) or ``"cpg"`` (the live synergy CPG in that clip's style; a looping clip
    file (DeepMimic or BVH, :func:`_walker_clip`) that is not a style of the shipped model is refitted into
    its sources first, and walked as a CPG style with the clip's cadence (clamped to ``REFIT_PERIOD_S``)
    and turn rate, :func:`walker_reference`; commanded at the speed of its blend with the home style,
    ``CPGReference.speed_mps``). ``mapping``, ``cycle``, ``retarget``: how a BVH file is read
    (:func:`_walker_clip`)."""
    if kind == "cpg":
        model = load_default_model()
        if clip in model.styles and model.styles[clip].periodic:
            return CPGReference(model=model, style=clip)
        c = _walker_clip(clip, mapping, cycle, retarget)
        model, name, _ = refit_style(c, model)
        return walker_reference(model, name, c, clip_share)
    if kind == "clip":
        return ClipReference(_walker_clip(clip, mapping, cycle, retarget))
    raise GaitReferenceError(f"reference kind {kind!r}: expected 'clip' or 'cpg'")
