"""The synergy CPG: synthesis against the offline model, fast maps against the SVR, morph endpoints,
speed, phase reset, one-shot trigger at any phase, determinism."""

import numpy as np
import pytest

from synergait.controllers.cpg import CPGError, SynergyCPG, offline_reconstruction
from synergait.controllers.kinematic import channels_to_hinges_fast
from synergait.learning import mocap
from synergait.learning.primitive_maps import attach_maps, fit_primitive_maps, synthetic_model

ARMS = np.array([("shoulder" in c or "elbow" in c) for c in mocap.CHANNELS])


@pytest.fixture(scope="module")
def model():
    m = synthetic_model(7)
    return attach_maps(m, fit_primitive_maps(m))


def _settled_cycle(model, style, ticks_per_sample=4, settle_cycles=3.0):
    N = model.n_samples
    T = model.style(style).period_s
    cpg = SynergyCPG(model, None, 1, T / (N * ticks_per_sample), style=style)
    for _ in range(int(settle_cycles * N * ticks_per_sample)):
        cpg.step()
    out, ph = [], []
    for _ in range(int(2.2 * N * ticks_per_sample)):  # the first phase-0 crossing may come ~1 cycle late
        out.append(cpg.step()[0])
        ph.append(cpg.phase[0])
    out, un = np.array(out), np.unwrap(ph)
    start = np.ceil(un[0] / (2 * np.pi)) * 2 * np.pi
    tgt = start + np.arange(N) * 2 * np.pi / N
    return np.stack([np.interp(tgt, un, out[:, d]) for d in range(out.shape[1])], 1)


@pytest.mark.parametrize("style", ["a", "b"])
def test_online_cycle_matches_the_offline_model(model, style):
    on = _settled_cycle(model, style)
    off = offline_reconstruction(model, style)
    var = np.sum((off - off.mean(0)) ** 2)
    assert np.sum((on - off) ** 2) / var < 0.01  # < 1 % unexplained variance w.r.t. the offline model


def test_table_evaluator_equals_svr_evaluator(model):
    kw = dict(n_chars=3, dt=1 / 60, phase0=[0.0, 2.0, 4.5])
    fast = SynergyCPG(model, **kw)
    ref = SynergyCPG(model, evaluator="svr", **kw)
    for cpg in (fast, ref):
        cpg.morph([0.0, 0.3, 1.0], "a", "b")
        cpg.trigger_one_shot([1])
    for _ in range(40):
        a, b = fast.step(), ref.step()
    assert np.array_equal(fast.state, ref.state)  # same dynamics
    assert np.abs(a - b).max() < 1e-3  # [rad]: table interpolation error only


def test_morph_endpoints_reproduce_each_style(model):
    both = SynergyCPG(model, None, 2, 1 / 60, styles=("a", "b"), phase0=[0.5, 0.5])
    both.morph([1.0, 0.0], "a", "b")
    both.reset_phase([0, 1], 0.5)  # the initial state depends on the style's eigenfrequency
    only_a = SynergyCPG(model, None, 1, 1 / 60, styles=("a",), phase0=0.5)
    only_b = SynergyCPG(model, None, 1, 1 / 60, styles=("b",), phase0=0.5)
    for _ in range(90):
        x, xa, xb = both.step(), only_a.step(), only_b.step()
    assert np.array_equal(both.state[0], only_a.state[0])
    assert np.array_equal(x[0], xa[0])
    assert np.abs(both.state[1] - only_b.state[0]).max() < 1e-12
    assert np.abs(x[1] - xb[0]).max() < 1e-9  # delays may differ by a whole turn (shortest-arc morph)
    # halfway: means and weights are the averages, the period is the average
    both.morph(0.5, "a", "b")
    both.step()
    sa, sb = model.style("a"), model.style("b")
    assert np.allclose(both.m[0], 0.5 * (sa.means + sb.means))
    assert both.w0[0] == pytest.approx(both.maps.w0_for_period(0.5 * (sa.period_s + sb.period_s)))


def test_same_seed_gives_identical_arrays(model):
    def run(seed):
        rng = np.random.default_rng(seed)
        cpg = SynergyCPG(model, None, 4, 1 / 60, phase0=rng.uniform(0, 2 * np.pi, 4))
        out = []
        for t in range(60):
            cpg.set_noise(rng.normal(scale=5.0, size=(4, cpg.n_osc)))
            if t == 10:
                cpg.trigger_one_shot([0, 2])
            out.append(cpg.step())
        return np.array(out), cpg.state.copy()

    (a1, s1), (a2, s2), (a3, _) = run(3), run(3), run(4)
    assert np.array_equal(a1, a2) and np.array_equal(s1, s2)
    assert not np.array_equal(a1, a3)


def test_reset_phase_and_phase_readout(model):
    cpg = SynergyCPG(model, None, 3, 1 / 60)
    for _ in range(30):
        cpg.step()
    before = cpg.phase.copy()
    cpg.reset_phase(np.array([True, False, True]), [1.0, 5.5])
    assert np.abs(cpg.phase[[0, 2]] - [1.0, 5.5]).max() < 1e-12
    assert cpg.phase[1] == before[1]
    assert np.abs(cpg.oscillator_phases[0] - 1.0).max() < 1e-12  # every oscillator of the character
    assert np.all((cpg.phase >= 0) & (cpg.phase < 2 * np.pi))
    r0 = np.linalg.norm(cpg.scaled_state()[1], axis=-1)
    cpg.entrain([1], 3.0, gain=0.5)  # half-way towards phase 3 rad, radii kept
    err0 = np.angle(np.exp(1j * (3.0 - before[1])))
    assert np.angle(np.exp(1j * (cpg.phase[1] - before[1]))) == pytest.approx(0.5 * err0, abs=1e-12)
    assert np.abs(np.linalg.norm(cpg.scaled_state()[1], axis=-1) - r0).max() < 1e-12
    assert cpg.phase01[1] == pytest.approx(cpg.phase[1] / (2 * np.pi))


@pytest.mark.parametrize("factor", [0.8, 1.25])
def test_speed_sets_the_period(model, factor):
    dt = 1 / 240
    cpg = SynergyCPG(model, None, 1, dt, style="a")
    cpg.set_speed(factor)
    cpg.reset_phase([0], 0.0)
    ph = []
    for _ in range(int(4 * 1.25 / factor / dt)):
        cpg.step()
        ph.append(cpg.phase[0])
    un = np.unwrap(ph)
    T = 2 * np.pi / np.polyfit(np.arange(len(un)) * dt, un, 1)[0]
    assert T == pytest.approx(model.style("a").period_s / factor, rel=3e-3)


def test_one_shot_triggered_at_any_phase_adds_the_same_arm_movement(model):
    phases = [0.0, 2.1, 4.2]
    cpg = SynergyCPG(model, None, 6, 1 / 60, phase0=phases + phases)  # 0-2 triggered, 3-5 twins
    for _ in range(7):
        cpg.step()
    cpg.trigger_one_shot([0, 1, 2])
    diffs, ys = [], []
    window = cpg.maps.window_s
    for _ in range(int(window * 60) + 1):
        x = cpg.step()
        diffs.append(x[:3] - x[3:])
        ys.append(cpg.one_shot_state[0])
    d = np.array(diffs)  # (T, 3, D)
    assert np.all(d[:, :, ~ARMS] == 0)  # legs, trunk untouched: the walking goes on
    assert np.abs(d - d[:, :1]).max() < 1e-12  # the same movement at every gait phase
    assert ys[-1] > 0.97 and np.all(np.diff(ys) >= 0)  # y runs 0 -> 1 within the window
    j = cpg.maps.one_shot_index
    s = model.sources[j]
    w = model.style("oneshot").weights[:, j]
    expect = np.abs(np.outer(s - s[0], w[ARMS])).max()
    assert np.abs(d[:, 0, ARMS]).max() == pytest.approx(expect, rel=0.05)
    # a second trigger plays it backwards to rest
    cpg.trigger_one_shot([0])
    for _ in range(int(window * 60) + 1):
        cpg.step()
    assert cpg.one_shot_state[0] < 0.03


def test_coupled_character_recovers_from_noise_on_one_oscillator(model):
    cpg = SynergyCPG(model, None, 2, 1 / 60, coupling_k=[1.0, 0.0])
    rng = np.random.default_rng(0)
    v = np.zeros((2, cpg.n_osc))
    w2 = cpg.w0[0] ** 2
    for _ in range(60):
        v[:, 1] = 2.0 * w2 * rng.standard_normal()
        cpg.set_noise(v)
        cpg.step()
    cpg.set_noise(0.0)

    def err():
        p = cpg.oscillator_phases
        return np.abs(np.angle(np.exp(1j * (p - p[:, :1])))).max(axis=1)

    e0 = err()
    assert e0.min() > 0.1  # both were perturbed
    for _ in range(int(3 * 1.25 * 60)):
        cpg.step()
    e = err()
    assert e[0] < 0.05 and e[1] > 0.1


def test_hinge_targets_and_shapes(model):
    cpg = SynergyCPG(model, None, 5, 1 / 60)
    x = cpg.step()
    assert x.shape == (5, len(mocap.CHANNELS))
    h = cpg.hinge_targets()
    assert h.shape == (5, len(mocap.HINGES)) and cpg.hinge_names == mocap.HINGES
    assert np.array_equal(h, channels_to_hinges_fast(x))
    assert np.abs(h - mocap.channels_to_hinges(x[:, None, :])[:, 0]).max() < 1e-9
    assert cpg.angle_velocity.shape == x.shape


def test_errors_name_the_culprit(model):
    with pytest.raises(CPGError, match="unknown style 'happy'"):
        SynergyCPG(model, None, 1, 1 / 60, styles=("a", "happy"))
    cpg = SynergyCPG(model, None, 2, 1 / 60)
    with pytest.raises(CPGError, match="style 'oneshot' is not among the morphable styles"):
        cpg.morph(0.5, "a", "oneshot")
    with pytest.raises(CPGError, match="character index 7 out of range for 2 characters"):
        cpg.trigger_one_shot([7])
    plain = synthetic_model(1, one_shot=False)
    plain = attach_maps(plain, fit_primitive_maps(plain))
    with pytest.raises(CPGError, match="no non-periodic source"):
        SynergyCPG(plain, None, 1, 1 / 60).trigger_one_shot([0])


def test_scalar_integration_of_few_characters_equals_the_array_path(model, monkeypatch):
    """Few characters integrate in plain floats; the array path (used for many characters) must give
    the same trajectory: noise, per-character coupling gains, speeds and a one-shot pulse included."""
    from synergait.controllers import cpg as cpg_module

    def run(scalar_max):
        monkeypatch.setattr(cpg_module, "SCALAR_MAX_CHARS", scalar_max)
        cpg = SynergyCPG(model, None, 3, 0.02, style="a", phase0=[0.0, 2.0, 4.0], coupling_k=[1.0, 0.0, 2.5])
        rng = np.random.default_rng(5)
        cpg.state[:, :cpg.Jp] += rng.normal(0.0, 0.3, cpg.state[:, :cpg.Jp].shape)
        cpg.set_speed([1.0, 0.8, 1.3])
        out = []
        for k in range(150):
            if k == 20:
                cpg.trigger_one_shot([1])
            cpg.set_noise(rng.normal(0.0, 0.4, (3, cpg.n_osc)))
            out.append(cpg.step().copy())
        return np.array(out), cpg.state.copy()

    (a, sa), (b, sb) = run(4), run(0)
    assert np.abs(sa - sb).max() < 1e-12
    assert np.abs(a - b).max() < 1e-12
    assert np.ptp(sa[:, -1, 0]) > 0.1  # the one-shot character moved, the others did not


@pytest.mark.parametrize("n", [1, 3, 16])
def test_compiled_table_synthesis_equals_the_numpy_lookup_bit_for_bit(model, n):
    """The table evaluator's lookup and weighted sum run compiled (controllers/cpg_kernel.py); they must
    equal the numpy specification ``m + (w * _lookup_table(z)).sum(1)`` exactly, also for morphed
    styles, scaled amplitudes and states off the limit cycle (the rollouts are chaotic)."""
    rng = np.random.default_rng(n)
    cpg = SynergyCPG(model, None, n, 0.02, styles=("a", "b"), phase0=rng.uniform(0, 6.28, n))
    cpg.set_style_weights(np.stack([1 - (w := rng.uniform(-0.5, 1.5, n)), w], axis=1))
    cpg.set_amplitude(rng.uniform(0.5, 1.2, n))
    cpg.state[:, :cpg.Jp] *= rng.uniform(0.0, 2.5, (n, cpg.Jp, 1))  # radii inside and past the table's
    z = cpg.scaled_state()
    want = cpg.m + (cpg.w * cpg._lookup_table(z)).sum(axis=1)
    assert np.array_equal(cpg._synthesize_table(z), want)


def test_morph_inputs_written_in_place_between_steps_take_effect(model):
    """step() skips the morph when its inputs are unchanged; callers (the crowd's world) also write
    style_weights / speed / amplitude / omega_offset in place, and those writes must still count:
    the same trajectory as a CPG whose morph is recomputed every step."""
    def run(skip):
        cpg = SynergyCPG(model, None, 2, 0.02, styles=("a", "b"), style="a", phase0=[0.0, 2.0])
        out = []
        for k in range(60):
            if k == 10:
                cpg.style_weights[1] = (0.4, 0.6)
            if k == 20:
                cpg.speed[0] = 1.2
            if k == 30:
                cpg.amplitude[:] = 0.8
            if k == 40:
                cpg.omega_offset[1] = 0.3
            if not skip:
                cpg._morph_seen = b""  # never equal: the morph is recomputed
            out.append(cpg.step().copy())
        return np.array(out), cpg.w0.copy()

    (a, w_a), (b, w_b) = run(True), run(False)
    assert np.array_equal(a, b) and np.array_equal(w_a, w_b)
    assert np.abs(a[15] - a[5]).max() > 1e-3  # the writes changed the pose


def test_style_phase_shift_delays_the_whole_style_pattern(model):
    """A style shifted by d cycles plays at CPG phase p what the unshifted style plays at p - d."""
    phases = np.linspace(0.0, 2 * np.pi, 9, endpoint=False)
    plain = SynergyCPG(model, None, len(phases), 0.01, style="b", phase0=phases - 2 * np.pi * 0.25)
    shifted = SynergyCPG(model, None, len(phases), 0.01, style="b", phase0=phases, style_phase_shift={"b": 0.25})
    assert np.abs(shifted.angles - plain.angles).max() < 1e-9
    other = SynergyCPG(model, None, len(phases), 0.01, style="a", phase0=phases, style_phase_shift={"b": 0.25})
    base = SynergyCPG(model, None, len(phases), 0.01, style="a", phase0=phases)
    assert np.abs(other.angles - base.angles).max() == 0.0  # unshifted styles are untouched
    assert np.abs(shifted.angles - SynergyCPG(model, None, len(phases), 0.01, style="b", phase0=phases).angles).max() > 1e-3
    with pytest.raises(CPGError, match="style_phase_shift"):
        SynergyCPG(model, None, 1, 0.01, style_phase_shift=[0.1, 0.2, 0.3])


# ---------------------------------------------------------------------------------------------
# the shipped model (delays spread over the whole cycle, canonical styles)


@pytest.fixture(scope="module")
def shipped():
    from synergait.learning.synergy_model import SynergyModel
    from synergait.paths import DATA_DIR

    return SynergyModel.load(DATA_DIR / "synergy_model.npz")


def _settled_morph_cycle(model, eta, a, b, ticks_per_sample=4, settle_cycles=3.0):
    """One settled cycle (N, D) of a CPG character at the eq. 5.4 blend eta * a + (1 - eta) * b."""
    N = model.n_samples
    T = eta * model.style(a).period_s + (1 - eta) * model.style(b).period_s
    cpg = SynergyCPG(model, None, 1, T / (N * ticks_per_sample), style=a)
    cpg.morph(eta, a, b)
    for _ in range(int(settle_cycles * N * ticks_per_sample)):
        cpg.step()
    out, ph = [], []
    for _ in range(int(2.2 * N * ticks_per_sample)):
        out.append(cpg.step()[0])
        ph.append(cpg.phase[0])
    out, un = np.array(out), np.unwrap(ph)
    start = np.ceil(un[0] / (2 * np.pi)) * 2 * np.pi
    tgt = start + np.arange(N) * 2 * np.pi / N
    return np.stack([np.interp(tgt, un, out[:, d]) for d in range(out.shape[1])], 1), cpg


@pytest.mark.parametrize("a, b", [("walk", "walk_forward"), ("turn_left1", "turn_right0")])
def test_morph_midpoint_weights_delays_and_pose_on_the_shipped_model(shipped, a, b):
    """eq. 5.4 at eta = 0.5 on the shipped model: the CPG's means, weights and rotation angles are
    the averages of the two styles' (delays as stored: the styles are canonical), and its settled
    cycle is the offline synthesis of that averaged style (< 2 % unexplained variance), which moves
    at least 0.92 as much as the mean of the two styles (knee range included)."""
    from synergait.benchmarks.morph_pose import midpoint_style
    from synergait.controllers.cpg import offline_reconstruction
    from synergait.learning.anechoic import reconstruct

    on, cpg = _settled_morph_cycle(shipped, 0.5, a, b)
    sa, sb = shipped.style(a), shipped.style(b)
    per = np.flatnonzero(shipped.source_periodic)
    N = shipped.n_samples
    np.testing.assert_allclose(cpg.m[0], 0.5 * (sa.means + sb.means), atol=1e-12)
    np.testing.assert_allclose(cpg.w[0], 0.5 * (sa.weights + sb.weights)[:, per].T, atol=1e-12)
    np.testing.assert_allclose(cpg.phi[0], -np.pi * (sa.delays + sb.delays)[:, per].T / N, atol=1e-9)
    mid = midpoint_style(sa, sb)
    off = reconstruct(shipped, mid).T  # (N, D)
    var = np.sum((off - off.mean(0)) ** 2)
    assert np.sum((on - off) ** 2) / var < 0.02

    def rms(x):
        return np.sqrt(np.mean((x - x.mean(0)) ** 2))

    ends = [offline_reconstruction(shipped, s) for s in (a, b)]
    assert rms(on) >= 0.92 * 0.5 * (rms(ends[0]) + rms(ends[1]))
    knees = [k for k, c in enumerate(shipped.channels) if "knee" in c]
    knee = lambda x: np.mean(np.ptp(x[:, knees], axis=0))  # noqa: E731
    assert knee(on) >= 0.85 * 0.5 * (knee(ends[0]) + knee(ends[1]))


def test_one_shot_weights_localised_without_the_arm_mask(shipped):
    """The shipped model's one-shot (punch) weights, played unmasked (one_shot_channels='all'):
    measured share of the triggered movement on the arm channels (the thesis found the one-shot
    localised on the arm: fig. 5.6). The learned weights put 0.75 of the movement's energy on the
    8 arm channels (shoulders, elbows) of 28; the rest is mostly the right knee and hips (the punch
    clip shifts its weight), so the 'arms' mask is still what keeps the legs walking."""
    phases = [0.0, 2.1]
    cpg = SynergyCPG(shipped, None, 4, 1 / 60, style="walk", phase0=phases + phases, one_shot_channels="all")
    for _ in range(5):
        cpg.step()
    cpg.trigger_one_shot([0, 1])
    diffs = []
    for _ in range(int(cpg.maps.window_s * 60) + 1):
        x = cpg.step()
        diffs.append(x[:2] - x[2:])
    d = np.array(diffs)
    arms = np.array([("shoulder" in c or "elbow" in c) for c in shipped.channels])
    share = np.sum(d[:, :, arms] ** 2) / np.sum(d ** 2)
    w = shipped.style("punch").weights[:, cpg.maps.one_shot_index]
    assert share == pytest.approx(np.sum(w[arms] ** 2) / np.sum(w ** 2), abs=1e-9)  # the weights, unmasked
    assert 0.7 <= share < 0.8  # mostly, not only, the arms
    assert np.abs(d - d[:, :1]).max() < 1e-12  # the same movement at every gait phase


def test_one_shot_blend_is_eq_5_4_on_the_one_shot_weights(shipped):
    """Weights learned mid-transition, played without a mask and blended by eq. 5.4 per character
    (e = 1, 0.5, 0; the gait's own weights on the non-periodic source are zero): the movement scales
    with e exactly, the gait phase is untouched, and its arm share is the learned weights' (measured
    0.739 on the shipped punch; the whole-clip fit's weights 0.750)."""
    from synergait.learning.datasets import build_matrix
    from synergait.learning.one_shot import arm_share, mid_transition_weights

    mt = mid_transition_weights(shipped, build_matrix([mocap.shipped_clip("punch")], shipped.n_samples), "punch")
    cpg = SynergyCPG(shipped, None, 4, 1 / 60, style="walk", phase0=[1.0] * 4)
    cpg.set_one_shot_weights(mt["weights"])
    cpg.set_one_shot_blend([1.0, 0.5, 0.0], [0, 1, 2])
    for _ in range(5):
        cpg.step()
    cpg.trigger_one_shot([0, 1, 2])
    d = []
    for _ in range(int(cpg.maps.window_s * 60) + 1):
        x = cpg.step()
        d.append(x[:3] - x[3])
    d = np.array(d)
    np.testing.assert_allclose(d[:, 1], 0.5 * d[:, 0], atol=1e-12)
    assert np.abs(d[:, 2]).max() < 1e-12
    assert np.abs(d[:, 0]).max() > 1.0
    assert np.ptp(cpg.phase) == 0.0
    share = np.sum(d[:, 0, _arms(shipped)] ** 2) / np.sum(d[:, 0] ** 2)
    assert share == pytest.approx(arm_share(mt["weights"], shipped.channels), abs=1e-9)
    assert 0.70 <= share < 0.78 and mt["arm_share_full_fit"] > share - 0.05
    assert mt["window"] == (mt["centre"] - 8, mt["centre"] + 8)
    with pytest.raises(CPGError, match=r"one-shot blend weights must lie in \[0, 1\], got -0.5"):
        cpg.set_one_shot_blend(-0.5, [0])
    with pytest.raises(CPGError, match=r"one-shot weights must be finite with shape \(28,\), got shape \(3,\)"):
        cpg.set_one_shot_weights(np.ones(3))


def _arms(model):
    return np.array([("shoulder" in c or "elbow" in c) for c in model.channels])


@pytest.mark.parametrize("bench_name", ["reconstruction", "perturbation"])
def test_benchmarks_on_the_shipped_model(bench_name):
    """bench reconstruction / perturbation on the shipped artifact (its delays span the whole cycle):
    online reconstruction of the walk within the thesis' 8.62 % and within 1.5 x the offline error;
    the coupled character recovers from the noise, the uncoupled one does not."""
    import argparse
    import importlib

    bench = importlib.import_module(f"synergait.benchmarks.{bench_name}")
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    r = bench.run(parser.parse_args([]))
    assert r["model"].endswith("synergy_model.npz") and r["method"] == "anechoic"
    if bench_name == "reconstruction":
        assert r["offline_unexplained"] < 0.02 and r["online_unexplained"] < 0.0862
        assert r["online_unexplained"] <= 1.5 * r["offline_unexplained"] and r["pass"] is True
        assert r["speed_error"] < 0.1
    else:
        assert r["coupled"]["recovered"] is True and r["uncoupled"]["recovered"] is False
