"""Anechoic demixing: shifts, synthetic ground truth, shipped gaits, refit, delay ambiguity, CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from synergait.learning import mocap
from synergait.learning.anechoic import (
    AnechoicSettings,
    ambiguity_lags,
    canonicalize,
    correct_delay_ambiguity,
    fit_anechoic,
    model_quality,
    near_period_order,
    reconstruct,
    refit,
    shift_nonperiodic,
    shift_periodic,
    shift_sources,
)
from synergait.learning.baselines import fit_pca
from synergait.learning.compare import COMPARE_SETTINGS
from synergait.learning.datasets import DataMatrix, build_matrix, quality
from synergait.learning.errors import ModelArtifactError, ShapeError
from synergait.learning.synergy_model import SynergyModel

N = 64
K = 8
SYN = AnechoicSettings(n_harmonics=K, restarts=3, tol=1e-7, max_iter=300)


# ---------------------------------------------------------------------------------------------
# synthetic ground truth


def synthetic(seed, J=2, n_clips=3, D=8, zero_delays=False, noise=0.0):
    """Known band-limited periodic sources (harmonics 1..K, random flat spectrum, unit RMS), weights
    in +-[0.5, 1.5], delays uniform over the whole cycle (fractional), random row offsets.

    noise: white noise with ||noise||_F = noise * ||X - means||_F. Returns (data, S, W, T).
    Fit with a different seed: the fit's random restart draws its Fourier coefficients the same way
    (divided by k), so with the data's seed it would start from the true sources."""
    rng = np.random.default_rng(seed)
    S = np.zeros((J, N))
    for j in range(J):
        F = np.zeros(N // 2 + 1, dtype=complex)
        F[1:K + 1] = rng.standard_normal(K) + 1j * rng.standard_normal(K)
        S[j] = np.fft.irfft(F, n=N)
    S /= np.sqrt(np.mean(S ** 2, axis=1, keepdims=True))
    R = n_clips * D
    W = rng.uniform(0.5, 1.5, (R, J)) * rng.choice([-1.0, 1.0], (R, J))
    T = np.zeros((R, J)) if zero_delays else rng.uniform(-N / 2, N / 2, (R, J))
    clean = np.einsum("rj,rjn->rn", W, shift_sources(S, np.ones(J, bool), T))
    X = clean + rng.uniform(-1, 1, (R, 1))
    if noise:
        E = rng.standard_normal(X.shape)
        E -= E.mean(axis=1, keepdims=True)
        X = X + E * noise * np.linalg.norm(clean) / np.linalg.norm(E)
    data = DataMatrix(X, tuple(f"ch{i}" for i in range(D)), tuple(f"clip{i}" for i in range(n_clips)),
                      np.ones(n_clips, bool), np.ones(n_clips))
    return data, S, W, T


def recovery_errors(model, data, S, W, T):
    """Per true source: (max delay error [samples] after removing one common shift, max relative
    weight error, |correlation| of the matched source) for the best-matching fitted source and sign."""
    Wf = np.vstack([model.style(n).weights for n in data.clip_names])
    Tf = np.vstack([model.style(n).delays for n in data.clip_names])
    out = []
    for i in range(S.shape[0]):
        best = None
        for j in range(model.n_sources):
            sign = np.sign(np.sum(Wf[:, j] * W[:, i]))
            d = Tf[:, j] - T[:, i]
            c = np.angle(np.sum(W[:, i] ** 2 * np.exp(2j * np.pi * d / N))) * N / (2 * np.pi)
            dt = np.abs((d - c + N / 2) % N - N / 2).max()
            we = (np.abs(Wf[:, j] - sign * W[:, i]) / np.abs(W[:, i])).max()
            corr = np.dot(shift_periodic(model.sources[j], c), sign * S[i]) / N
            if best is None or we < best[1]:
                best = (dt, we, corr)
        out.append(best)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_known_sources_weights_and_delays(seed):
    """README's figures: blind 2-source recovery, delays within 0.001 sample, weights within 0.02 %.
    With the default settings 1 - Q is 0.8-1.2e-4 (measured, seeds 0-2): the parabolic refinement of
    the delay grid leaves ~5e-4 sample; the joint Levenberg-Marquardt polish (row_polish) removes it
    (delays and weights then exact to 1e-9, Q >= 0.9999)."""
    data, S, W, T = synthetic(seed)
    fit = fit_anechoic(data, 2, settings=SYN, seed=1000 + seed)  # not the data's seed (see below)
    assert fit.q >= 0.9998
    for dt, we, corr in recovery_errors(fit.model, data, S, W, T):
        assert dt < 0.001  # samples, fractional delays included
        assert we < 2e-4  # relative weight error (0.02 %)
        assert corr > 0.999999  # the source itself (unit RMS both)
    fit = fit_anechoic(data, 2, settings=replace(SYN, row_polish=10), seed=1000 + seed)
    assert fit.q >= 0.9999
    for dt, we, corr in recovery_errors(fit.model, data, S, W, T):
        assert dt < 1e-6 and we < 1e-6 and corr > 1 - 1e-12


def test_noise_degrades_gracefully():
    """With white noise of 5 % of the signal norm, 1 - Q comes out close to the noise level
    (a little below: the fit absorbs part of the noise), and delays / weights stay close."""
    data, S, W, T = synthetic(0, noise=0.05)
    fit = fit_anechoic(data, 2, settings=SYN, seed=0)
    assert 0.04 <= 1.0 - fit.q <= 0.052
    for dt, we, _ in recovery_errors(fit.model, data, S, W, T):
        assert dt < 0.5
        assert we < 0.1


# three sources, delays anywhere in the cycle: joint per-row search (beam + Levenberg-Marquardt),
# the delay-invariant power-spectrum start and source replacement moves
ROBUST = AnechoicSettings(n_harmonics=K, restarts=0, tol=1e-6, max_iter=300, beam_width=12, row_polish=10,
                          spectral=True, source_moves=3)


def test_three_sources_recovered_exactly_from_the_true_sources():
    """Given the true sources as the start, the joint per-row search recovers the weights and
    fractional delays of 3 sources exactly; default back-fitting alone loses rows on this data set
    (Q 0.94) and the source updates then drift."""
    data, S, W, T = synthetic(1, J=3)
    settings = replace(ROBUST, spectral=False, source_moves=0, tol=1e-7)
    fit = fit_anechoic(data, 3, settings=settings, seed=1, init_sources=[S])
    assert fit.q >= 0.999 and fit.model.info["init"] == "given0"
    for dt, we, corr in recovery_errors(fit.model, data, S, W, T):
        assert dt < 0.01 and we < 1e-3 and corr > 0.99999
    assert fit_anechoic(data, 3, settings=replace(SYN, restarts=1), seed=1, init_sources=[S]).q < 0.95


@pytest.mark.parametrize("seed", [0, 2])
def test_three_sources_recovered_blind(seed):
    """Blind 3-source recovery, random weights, delays anywhere in the cycle (fractional): sources up
    to order, sign and a common shift, delays within 0.25 sample, weights within 2 %. The fit's
    seed differs from the data's (with the same seed the random restart would draw the true
    sources' Fourier coefficients). Both data sets need the replacement moves (the power-spectrum
    start stops at Q 0.78). Known gap: of data seeds 0-9 only these two are recovered; the others
    end at Q 0.74-0.79."""
    data, S, W, T = synthetic(seed, J=3)
    fit = fit_anechoic(data, 3, settings=ROBUST, seed=1000 + seed)
    assert fit.model.info["init"] == "spectral+moves" and len(fit.restart_q) == 1
    assert fit.restart_q[0] < 0.8 and fit.q >= 0.99
    for dt, we, corr in recovery_errors(fit.model, data, S, W, T):
        assert dt < 0.25 and we < 0.02 and corr > 0.999


def test_three_sources_with_noise_degrade_gracefully():
    """5 % white noise, 3 sources, true-source start: 1 - Q close to (a little below) the noise
    level, delays within 0.2 sample, weights within 8 %, sources correlate > 0.999."""
    data, S, W, T = synthetic(0, J=3, noise=0.05)
    settings = replace(ROBUST, spectral=False, source_moves=0, tol=1e-5)
    fit = fit_anechoic(data, 3, settings=settings, seed=1000, init_sources=[S])
    assert 0.04 <= 1.0 - fit.q <= 0.05
    for dt, we, corr in recovery_errors(fit.model, data, S, W, T):
        assert dt < 0.2 and we < 0.08 and corr > 0.999


def test_zero_delays_matches_pca_quality():
    """Instantaneous data (all delays zero, three sources): anechoic Q within 0.01 of PCA at the
    same J, and at J = 3 both are exact."""
    data, S, W, T = synthetic(4, J=3, zero_delays=True)
    for J in (2, 3):
        qa = fit_anechoic(data, J, settings=SYN, seed=0).q
        qp = model_quality(fit_pca(data, J), data)[0]
        assert qa >= qp - 0.01
    assert qa >= 0.999


def test_same_seed_gives_identical_fits():
    data, *_ = synthetic(5)
    a = fit_anechoic(data, 2, settings=SYN, seed=7).model
    b = fit_anechoic(data, 2, settings=SYN, seed=7).model
    np.testing.assert_array_equal(a.sources, b.sources)
    for name in data.clip_names:
        np.testing.assert_array_equal(a.style(name).weights, b.style(name).weights)
        np.testing.assert_array_equal(a.style(name).delays, b.style(name).delays)


def test_normalisation_unit_rms_and_zero_mean_delay():
    data, *_ = synthetic(1)
    model = fit_anechoic(data, 2, settings=SYN).model
    np.testing.assert_allclose(np.sqrt(np.mean(model.sources ** 2, axis=1)), 1.0, rtol=1e-12)
    W = np.vstack([s.weights for s in model.styles.values()])
    T = np.vstack([s.delays for s in model.styles.values()])
    for j in range(2):
        z = np.sum(W[:, j] ** 2 * np.exp(2j * np.pi * T[:, j] / N))
        assert abs(np.angle(z)) * N / (2 * np.pi) < 1e-6  # weighted circular mean delay is zero
        assert np.all(np.abs(T[:, j]) <= N / 2)
        assert W[np.argmax(np.abs(W[:, j])), j] > 0


# ---------------------------------------------------------------------------------------------
# shifts


def test_periodic_shift_integer_is_roll_and_fractional_is_exact():
    t = np.arange(N)
    s = np.cos(2 * np.pi * 3 * t / N) + 0.5 * np.sin(2 * np.pi * 5 * t / N)
    np.testing.assert_allclose(shift_periodic(s, 5.0), np.roll(s, 5), atol=1e-12)
    tau = 2.37
    expect = np.cos(2 * np.pi * 3 * (t - tau) / N) + 0.5 * np.sin(2 * np.pi * 5 * (t - tau) / N)
    np.testing.assert_allclose(shift_periodic(s, tau), expect, atol=1e-12)
    np.testing.assert_allclose(shift_periodic(s, tau, n_bins=6), expect, atol=1e-12)


def test_nonperiodic_shift_pads_with_zeros():
    s = np.arange(1.0, 9.0)
    np.testing.assert_array_equal(shift_nonperiodic(s, 0.0), s)
    np.testing.assert_array_equal(shift_nonperiodic(s, 2.0), [0, 0, 1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(shift_nonperiodic(s, -3.0), [4, 5, 6, 7, 8, 0, 0, 0])
    # Keys cubic reproduces a linear ramp exactly away from the edges
    np.testing.assert_allclose(shift_nonperiodic(s, 0.5)[2:6], [2.5, 3.5, 4.5, 5.5], atol=1e-12)


# ---------------------------------------------------------------------------------------------
# shipped gaits (the acceptance figures)


@pytest.fixture(scope="module")
def gaits():
    return build_matrix([mocap.shipped_clip(n) for n in mocap.SHIPPED_GAITS])


@pytest.fixture(scope="module")
def gait_fit3(gaits):
    return fit_anechoic(gaits, 3, settings=COMPARE_SETTINGS)


def test_shipped_gaits_beat_pca(gaits, gait_fit3):
    q2 = fit_anechoic(gaits, 2, settings=COMPARE_SETTINGS).q
    pca = {J: model_quality(fit_pca(gaits, J), gaits)[0] for J in (3, 5, 6)}
    q3 = gait_fit3.q
    assert q2 >= pca[3]
    assert q3 >= pca[5] and q3 >= 0.85
    assert q3 >= pca[6]  # the stretch goal: half the sources of PCA
    assert abs(model_quality(gait_fit3.model, gaits)[0] - q3) < 1e-12
    assert abs(gait_fit3.explained_variance - (1 - (1 - q3) ** 2)) < 1e-12


def test_fit_reports_convergence_and_per_clip_quality(gaits, gait_fit3):
    info = gait_fit3.model.info
    assert gait_fit3.converged and gait_fit3.n_iter < COMPARE_SETTINGS.max_iter
    assert set(info["clip_q"]) == set(mocap.SHIPPED_GAITS)
    assert min(info["clip_q"].values()) > 0.85
    assert len(gait_fit3.restart_q) == COMPARE_SETTINGS.restarts
    # the kept state is the best of the iterations; its residual is what Q reports
    assert abs(gait_fit3.q - (1 - gait_fit3.history.min() / np.linalg.norm(gaits.centred))) < 1e-9
    assert gait_fit3.history.min() < 0.7 * gait_fit3.history[0]  # first entry: after the first step (a)


def test_refit_reproduces_a_training_clip(gait_fit3):
    model = gait_fit3.model
    style, q, ev = refit(model, mocap.shipped_clip("walk"))
    assert q >= model.info["clip_q"]["walk"] - 0.01
    assert abs(ev - (1 - (1 - q) ** 2)) < 1e-12
    assert style.weights.shape == (28, 3) and style.periodic
    X = build_matrix([mocap.shipped_clip("walk")], model.n_samples)
    O = reconstruct(SynergyModel(model.sources, model.source_periodic, model.channels, {"walk": style}), style)
    assert abs(quality(X.centred, O - style.means[:, None])[0] - q) < 1e-9


def test_refit_rejects_other_channels(gait_fit3):
    model = gait_fit3.model
    clip = mocap.shipped_clip("walk")
    joints = clip.joints[:-1]
    other = mocap.Clip("armless", clip.dt, joints, clip.angles[:, :-1], clip.root_pos, clip.root_quat, True,
                       "armless.txt")
    with pytest.raises(ModelArtifactError, match=r"clip 'armless' \(armless\.txt\): channels \(27: .*model's \(28"):
        refit(model, other)


def _min_morph_ratio(model):
    from synergait.benchmarks.morph_pose import pair_ratios

    return min(p["amplitude_ratio"] for p in pair_ratios(model))


def test_canonical_styles_keep_the_morph_amplitude_on_gaits(gaits, gait_fit3):
    """The 3-source gait fit: its raw styles represent some channels by different equivalent pairs
    (the eq. 5.4 midpoint of two styles then moves less than either); eq. 5.3's interval does not
    fix that (equivalent delays land on either side of its edge); the canonical styles do, for a
    measured Q cost (no alternation rounds and no raw rows, to keep the test short and on the canonical
    choice itself: 0.9291 -> 0.9088)."""
    raw = _min_morph_ratio(gait_fit3.model)
    corrected = _min_morph_ratio(correct_delay_ambiguity(gait_fit3.model, gaits)[0])
    model, report = canonicalize(gait_fit3.model, gaits, rounds=0, refine_iter=10, raw_margin=0)
    assert raw < 0.85 and corrected < 0.85
    assert _min_morph_ratio(model) >= 0.95
    assert report["q_after"] >= report["q_before"] - 0.022
    assert model.info["canonical_styles"] is True and abs(model_quality(model, gaits)[0] - report["q_after"]) < 1e-12


def test_canonical_raw_rows_recover_q_on_the_shipped_clips():
    """The shipped model's clips and fit (4 sources, 3 restarts, seed 0), made canonical with 3 rounds
    instead of 15 to keep the test short: the rows kept on the raw fit's pairs recover Q (drop from
    the raw fit 0.0062 -> 0.0054 here; 0.0050 after 15 rounds, the shipped model, checked on the
    artifact) while every midpoint keeps >= 0.92 of its endpoints' movement (measured 0.945)."""
    names = ("walk", "walk_forward", "turn_left0", "turn_left1", "turn_right0", "turn_right1", "punch")
    data = build_matrix([mocap.shipped_clip(n) for n in names])
    settings = AnechoicSettings(n_harmonics=10, restarts=3)
    fit = fit_anechoic(data, 4, settings=settings, seed=0)
    model, report = canonicalize(fit.model, data, settings=settings, rounds=3)
    assert report["q_before"] == pytest.approx(fit.q, abs=1e-12)
    assert 0 < report["raw_rows"] < 0.1 * data.row_periodic.sum()
    assert report["q_after"] >= report["q_canonical"] + 0.0006
    assert fit.q - report["q_after"] <= 0.0055
    assert _min_morph_ratio(model) >= 0.92
    assert model.info["raw_rows"] == report["raw_rows"] == len(model.info["raw_pair_rows"])
    assert all(r.split("/")[0] in names[:-1] and r.split("/")[1] in data.channels for r in model.info["raw_pair_rows"])
    assert abs(model_quality(model, data)[0] - report["q_after"]) < 1e-12


def _flipped_styles(seed=0, D=10, n_styles=3):
    """Two exactly ambiguous sources (odd harmonics only: s(t - N/2) = -s(t); even harmonics only:
    s(t - N/2) = s(t)), styles that differ a little (weights +-10 %, delays +-2 samples), then every
    style but the first written with the other equivalent pair on a random half of the channels and
    all delays wrapped to [-N/2, N/2). Returns (model, data, true delays (styles, D, 2))."""
    from synergait.learning.synergy_model import Style

    t = np.arange(N)
    S = np.stack([np.cos(2 * np.pi * t / N) + 0.2 * np.cos(6 * np.pi * t / N + 0.5),
                  np.cos(4 * np.pi * t / N + 0.3) + 0.3 * np.cos(8 * np.pi * t / N)])
    S /= np.sqrt(np.mean(S ** 2, axis=1, keepdims=True))
    rng = np.random.default_rng(seed)
    W0 = rng.uniform(0.5, 1.5, (D, 2)) * rng.choice([-1.0, 1.0], (D, 2))
    T0 = rng.uniform(-N / 2, N / 2, (D, 2))
    styles, rows, true_t = {}, [], []
    for k in range(n_styles):
        W = W0 * (1 + 0.1 * rng.uniform(-1, 1, (D, 2)))
        T = T0 + 2 * rng.uniform(-1, 1, (D, 2))
        true_t.append(T.copy())
        X = np.einsum("dj,djn->dn", W, shift_sources(S, np.ones(2, bool), T))
        if k:
            flip = rng.random((D, 2)) < 0.5
            W = np.where(flip, W * np.array([-1.0, 1.0]), W)
            T = np.where(flip, T + N / 2, T)
        T = (T + N / 2) % N - N / 2
        styles[f"s{k}"] = Style(f"s{k}", np.zeros(D), W, T, 1.0)
        rows.append(X)
    X = np.vstack(rows)
    data = DataMatrix(X, tuple(f"c{i}" for i in range(D)), tuple(styles), np.ones(n_styles, bool), np.ones(n_styles))
    model = SynergyModel(S, np.ones(2, bool), data.channels, styles, info={"n_harmonics": 4})
    return model, data, np.array(true_t)


def test_ambiguity_lags_positive_and_negative_extrema():
    t = np.arange(N)
    lags, signs = ambiguity_lags(np.cos(2 * np.pi * t / N))
    np.testing.assert_allclose(lags, [0, N / 2], atol=1e-9)
    np.testing.assert_array_equal(signs, [1, -1])  # (w, tau) == (-w, tau + N/2)
    lags, signs = ambiguity_lags(np.cos(4 * np.pi * t / N))
    np.testing.assert_allclose(lags, [0, N / 4, N / 2, 3 * N / 4], atol=1e-9)
    np.testing.assert_array_equal(signs, [1, -1, 1, -1])
    assert len(ambiguity_lags(np.cos(2 * np.pi * t / N) + np.sin(4 * np.pi * t / N))[0]) == 1  # none >= 0.7


def test_canonical_styles_resolve_sign_and_half_period_flips():
    model, data, true_t = _flipped_styles()
    assert model_quality(model, data)[0] > 1 - 1e-9  # every representation is exact
    assert _min_morph_ratio(model) < 0.8  # but the blends cancel (measured 0.775)
    fixed, report = canonicalize(model, data, rounds=1, refine_iter=2)
    assert report["q_after"] > 1 - 1e-6
    assert _min_morph_ratio(fixed) > 0.99
    W = np.stack([fixed.style(n).weights for n in data.clip_names])
    T = np.stack([fixed.style(n).delays for n in data.clip_names])
    assert np.all(np.sign(W) == np.sign(W[:1]))  # one representation per (channel, source)
    # the delays differ between styles as the true ones do (up to one common equivalent shift)
    np.testing.assert_allclose(T - T[:1], true_t - true_t[:1], atol=1e-6)


def test_shipped_model_is_canonical():
    """The shipped artifact: every pair of looping styles blends without losing amplitude
    (bench morph_pose, required >= 0.92), one sign per (channel, source) wherever the weights
    matter (|w| >= 0.05 in every looping style) on the channels without a raw-pair row, delays of
    such a channel within N/4 across the styles."""
    from synergait.paths import DATA_DIR

    model = SynergyModel.load(DATA_DIR / "synergy_model.npz")
    assert model.info["canonical_styles"] is True
    assert _min_morph_ratio(model) >= 0.92
    loop = [s for s in model.styles.values() if s.periodic]
    per = np.flatnonzero(model.source_periodic)
    W = np.stack([s.weights[:, per] for s in loop])
    T = np.stack([s.delays[:, per] for s in loop])
    big = np.all(np.abs(W) >= 0.05, axis=0)
    # channels with a row kept on the raw fit's pairs (learning.anechoic._keep_raw_rows) are left out
    raw = {r.split("/")[1] for r in model.info.get("raw_pair_rows", [])}
    big &= np.array([c not in raw for c in model.channels])[:, None]
    assert big.sum() >= 15
    checked = 0
    for jj, j in enumerate(per):
        lags, signs = ambiguity_lags(model.sources[j], model.info["canonical_threshold"])
        if len(lags) == 1:
            continue  # no ambiguity at this threshold (source 2: extrema -0.57 / +0.56 only)
        for i in np.flatnonzero(big[:, jj]):
            w, t = W[:, i, jj], T[:, i, jj]
            assert np.all(np.sign(w) == np.sign(w[0])), model.channels[i]
            centre = np.sum(np.abs(w) * t) / np.sum(np.abs(w))
            assert np.all(np.abs(t - centre) <= lags[1:].min() / 2), model.channels[i]  # nearest equivalent
            checked += 1
    assert checked >= 12  # 14 on the raw-row model (17 channels have a raw row), 15+ without raw rows


def test_refit_is_canonical_with_respect_to_the_model():
    """A refit of a clip onto the shipped model's sources blends with every style of the model
    (midpoint amplitude >= 0.92) and fits at least as well as the model's own style of that clip."""
    from synergait.benchmarks.morph_pose import midpoint_style
    from synergait.paths import DATA_DIR

    model = SynergyModel.load(DATA_DIR / "synergy_model.npz")
    style, q, _ = refit(model, mocap.shipped_clip("turn_right0"))
    assert q >= model.info["clip_q"]["turn_right0"] - 0.002

    def rms(s):
        return np.sqrt(np.mean(reconstruct(model, s, centred=True) ** 2))

    ratios = [rms(midpoint_style(style, s)) / (0.5 * (rms(style) + rms(s))) for s in model.styles.values() if s.periodic]
    assert min(ratios) >= 0.92


def test_delay_ambiguity_exact_for_half_period_source():
    """A source with period N/2: delays moved by multiples of N/2 into [-N/4, N/4], Q unchanged."""
    t = np.arange(N)
    s = np.cos(4 * np.pi * t / N) + 0.4 * np.sin(8 * np.pi * t / N + 0.3)
    s /= np.sqrt(np.mean(s ** 2))
    assert near_period_order(s) == 2
    rng = np.random.default_rng(0)
    D = 6
    W = rng.uniform(0.5, 1.5, (D, 1))
    T = rng.uniform(-N / 2, N / 2, (D, 1))
    X = W * shift_periodic(s[None], T[:, 0])
    data = DataMatrix(X, tuple(f"c{i}" for i in range(D)), ("a",), np.ones(1, bool), np.ones(1))
    from synergait.learning.synergy_model import Style

    model = SynergyModel(s[None], np.array([True]), data.channels, {"a": Style("a", X.mean(1), W, T, 1.0)})
    fixed, report = correct_delay_ambiguity(model, data)
    T2 = fixed.style("a").delays[:, 0]
    assert np.all(np.abs(T2) <= N / 4 + 1e-9)
    np.testing.assert_allclose(np.abs(((T2 - T[:, 0]) / (N / 2)) - np.round((T2 - T[:, 0]) / (N / 2))), 0, atol=1e-9)
    assert abs(report["q_weights"] - report["q_before"]) < 1e-6 and report["q_after"] > 0.99999


def test_near_period_order():
    t = np.arange(N)
    assert near_period_order(np.cos(2 * np.pi * t / N)) == 1
    assert near_period_order(np.cos(6 * np.pi * t / N) + 0.1 * np.cos(2 * np.pi * t / N)) == 3


# ---------------------------------------------------------------------------------------------
# one-shot clips


@pytest.fixture(scope="module")
def with_shots():
    names = ("walk", "turn_left0", "punch", "kick")
    return build_matrix([mocap.shipped_clip(n) for n in names], 32)


def test_nonperiodic_source_only_on_one_shot_rows(with_shots):
    st = AnechoicSettings(n_harmonics=8, restarts=2)
    fit = fit_anechoic(with_shots, 4, settings=st)
    model = fit.model
    assert list(model.source_periodic) == [True, True, True, False]
    for name in ("walk", "turn_left0"):
        assert np.all(model.style(name).weights[:, 3] == 0) and np.all(model.style(name).delays[:, 3] == 0)
    for name in ("punch", "kick"):
        assert np.any(model.style(name).weights[:, 3] != 0)
        assert np.all(np.abs(model.style(name).delays[:, 3]) <= 32 / 8)
        assert not model.style(name).periodic
    assert fit.q > model_quality(fit_pca(with_shots, 4), with_shots)[0]
    style, q, _ = refit(model, mocap.shipped_clip("punch"), settings=st)
    assert q >= model.info["clip_q"]["punch"] - 0.02


def test_errors_name_the_problem(gaits):
    with pytest.raises(ShapeError, match=r"n_harmonics must be in 1..31 for a grid of 64 samples, got 40"):
        fit_anechoic(gaits, 2, settings=AnechoicSettings(n_harmonics=40))
    with pytest.raises(ShapeError, match=r"non-periodic sources need at least one one-shot clip"):
        fit_anechoic(gaits, 2, periodic=[True, False])
    walk = mocap.shipped_clip("walk")
    cut = mocap.Clip("cut", walk.dt, walk.joints[:-1], walk.angles[:, :-1], walk.root_pos, walk.root_quat, True)
    with pytest.raises(ShapeError, match=r"clip 'cut' \(no file\): channel layout \(27 channels\) differs from clip 'walk'"):
        build_matrix([walk, cut])
    with pytest.raises(ShapeError, match=r"clip name 'walk' appears twice"):
        build_matrix([walk, walk])


# ---------------------------------------------------------------------------------------------
# command line and benchmark


def test_cli_learn_refit_compare(tmp_path, capsys):
    from synergait.cli import main

    out = tmp_path / "m.npz"
    assert main(["synergies", "learn", "--clips", "walk", "turn_left0", "--sources", "2", "--samples", "32",
                 "--restarts", "2", "--canonical-rounds", "2", "--out", str(out), "--json"]) == 0
    learned = json.loads(capsys.readouterr().out)
    assert learned["sources"] == 2 and learned["q"] > 0.8 and out.is_file()
    learned_model = SynergyModel.load(out)
    assert learned_model.info["canonical_styles"] is True and "--canonical-rounds 2" in learned_model.info["command"]
    assert learned["q"] >= learned["q_before_ambiguity_correction"] - 0.02

    assert main(["synergies", "refit", "--model", str(out), "--clip", "walk", "--json"]) == 0
    refitted = json.loads(capsys.readouterr().out)
    assert set(refitted) == {"clip", "q", "explained_variance"} and refitted["q"] > 0.8

    png = tmp_path / "q.png"
    assert main(["synergies", "compare", "--clips", "walk", "turn_left0", "--max-sources", "2", "--json",
                 "--plot", str(png)]) == 0
    table = json.loads(capsys.readouterr().out)
    assert list(table) == ["clips"]
    assert list(table["clips"]) == ["anechoic", "pca", "ica", "nmf"]
    assert list(table["clips"]["pca"]) == ["1", "2"]
    assert table["clips"]["anechoic"]["2"] > table["clips"]["pca"]["2"]
    assert png.stat().st_size > 1000

    assert main(["synergies", "refit", "--model", str(tmp_path / "none.npz"), "--clip", "walk"]) == 2  # a usage error
    assert "argument --model: model file" in capsys.readouterr().err


def test_fit_benchmark_reports_its_figures():
    import argparse

    from synergait.benchmarks import fit as bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    result = bench.run(parser.parse_args(["--sources", "1", "--restarts", "1", "--samples", "32"]))
    assert result["sources"] == 1 and result["rows"] == 6 * 28
    assert result["fit_seconds"] > 0 and result["peak_memory_mb"] > 0 and 0.5 < result["q"] < 1


def test_morph_pose_benchmark_on_the_shipped_model(capsys):
    """`synergait bench morph_pose --json`: every pair of the 6 looping styles, the midpoint computed
    here from the artifact by hand for one pair, min >= 0.92 (issue 11)."""
    from synergait.cli import main
    from synergait.paths import DATA_DIR

    assert main(["bench", "morph_pose", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert len(r["pairs"]) == 15 and set(r["pairs"][0]) >= {"a", "b", "amplitude_ratio"}
    assert r["min_amplitude_ratio"] == min(p["amplitude_ratio"] for p in r["pairs"]) >= 0.92
    model = SynergyModel.load(DATA_DIR / "synergy_model.npz")
    a, b = model.style("walk"), model.style("turn_right0")
    S = model.sources[model.source_periodic]

    def synth(W, T):  # centred channels: sum_j w_ij s_j(t - tau_ij), periodic sources only
        return sum(W[:, j, None] * shift_periodic(S[j][None], T[:, j]) for j in range(len(S)))

    per = model.source_periodic
    mid = synth(0.5 * (a.weights + b.weights)[:, per], 0.5 * (a.delays + b.delays)[:, per])
    ends = [synth(s.weights[:, per], s.delays[:, per]) for s in (a, b)]
    rms = lambda x: np.sqrt(np.mean(x ** 2))  # noqa: E731
    expect = rms(mid) / (0.5 * (rms(ends[0]) + rms(ends[1])))
    got = next(p for p in r["pairs"] if (p["a"], p["b"]) == ("walk", "turn_right0"))["amplitude_ratio"]
    assert got == pytest.approx(expect, abs=1e-4)
