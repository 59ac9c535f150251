"""Bad files: corrupted model artifacts, gains JSON and scenario TOML with typos or bad values,
binary files, adjacency matrices of the wrong form. Each is refused on load with an error that
names the file and the key or array at fault; through the CLI it is one line and exit code 1.
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from synergait import cli
from synergait.controllers import balance
from synergait.controllers import scenarios as sc
from synergait.controllers.errors import ScenarioError
from synergait.learning.errors import ModelArtifactError
from synergait.learning.synergy_model import SynergyModel
from synergait.paths import DATA_DIR

SHIPPED_MODEL = DATA_DIR / "synergy_model.npz"
LOCKSTEP = (DATA_DIR / "scenarios" / "lockstep.toml").read_text()


def run(capsys, argv):
    code = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line_error(err: str) -> str:
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) >= 1 and lines[-1].startswith("synergait") and ": error: " in lines[-1], err
    return lines[-1]


# --- balance gains JSON --------------------------------------------------------------------------
def _gains_file(tmp_path, gains, name="gains.json"):
    p = tmp_path / name
    p.write_text(json.dumps({"gains": gains}))
    return p


GOOD = balance.BalanceGains().to_dict()
GAINS_CASES = [
    ("nan", {**GOOD, "lean": float("nan")}, "key 'gains.lean' = nan is not a finite number"),
    ("inf", {**GOOD, "torso_kp_roll": float("inf")}, "key 'gains.torso_kp_roll' = inf is not a finite number"),
    ("empty", {}, f"'gains' lacks {len(GOOD)} of {len(GOOD)} balance gains: torso_kp_pitch"),
    ("one missing", {k: v for k, v in GOOD.items() if k != "cd_sag"}, f"'gains' lacks 1 of {len(GOOD)} balance gains: cd_sag"),
    ("typo", {**{k: v for k, v in GOOD.items() if k != "stance_hip_kv"}, "stance_hip_kV": 10.0},
     "unknown balance gain(s) 'stance_hip_kV' (did you mean 'stance_hip_kv'?)"),
    ("string", {**GOOD, "cv_sag": "0.2"}, "key 'gains.cv_sag': '0.2' is not of type 'number'"),
    ("bool", {**GOOD, "lean": True}, "key 'gains.lean': True is not of type 'number'"),
    ("negative stiffness", {**GOOD, "torso_kp_yaw": -1.0}, "key 'gains.torso_kp_yaw': -1.0 is less than the minimum of 0"),
    ("fraction above 1", {**GOOD, "weight_support": 1.5}, "key 'gains.weight_support': 1.5 is greater than the maximum"),
    ("mode", {**GOOD, "ip_placement": 0.5}, "key 'gains.ip_placement': 0.5 is not one of [0, 1]"),
]


@pytest.mark.parametrize("label,gains,message", GAINS_CASES, ids=[c[0] for c in GAINS_CASES])
def test_gains_file_errors_name_the_file_and_the_key(tmp_path, label, gains, message):
    p = _gains_file(tmp_path, gains)
    with pytest.raises(balance.GainsFileError) as exc:
        balance.load_gains(p)
    assert str(exc.value).startswith(f"{p}: ")
    assert message in str(exc.value)


def test_gains_file_that_is_not_a_gains_object(tmp_path):
    cases = {"list.json": (b"[1, 2]", "key '<top level>': [1, 2] is not of type 'object'"),
             "nogains.json": (b'{"gain": {}}', "no 'gains' object"),
             "scalar.json": (b'{"gains": 3}', "key 'gains': 3 is not of type 'object'"),
             "broken.json": (b'{"gains": {', "not valid JSON"),
             "binary.json": (b"\xff\xfe\x00\x01", "not UTF-8 text (byte 0)")}
    for name, (data, message) in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(balance.GainsFileError, match=f"^{p}: .*"):
            balance.load_gains(p)
        try:
            balance.load_gains(p)
        except balance.GainsFileError as exc:
            assert message in str(exc)


def test_shipped_and_round_tripped_gains_load():
    g = balance.load_gains()
    assert g != balance.BalanceGains() and g.ip_placement == 1.0
    assert set(balance.read_gains_file(DATA_DIR / "balance_gains.json")) == set(GOOD)


def test_play_with_a_bad_gains_file_is_one_line_exit_1(capsys, tmp_path):
    p = _gains_file(tmp_path, {**GOOD, "lean": float("nan")})
    code, out, err = run(capsys, ["play", "--physics", "--seconds", "1", "--gains", p])
    assert code == 1 and out == ""
    assert one_line_error(err) == f"synergait: error: {p}: key 'gains.lean' = nan is not a finite number"
    p = _gains_file(tmp_path, {"torso_kp_pich": 1.0})
    code, _, err = run(capsys, ["bench", "push", "--gains", p])
    assert code == 1
    assert "unknown balance gain(s) 'torso_kp_pich' (did you mean 'torso_kp_pitch'?)" in one_line_error(err)


# --- synergy model artifacts ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def shipped():
    return SynergyModel.load(SHIPPED_MODEL)


def _saved(tmp_path, model, name):
    return model.save(tmp_path / name)


def test_sources_cut_short_of_the_metadata_are_refused(tmp_path, shipped, capsys):
    assert shipped.info["n_samples"] == 64
    p = _saved(tmp_path, dataclasses.replace(shipped, sources=shipped.sources[:, :50].copy()), "cut.npz")
    with pytest.raises(ModelArtifactError, match=r"cut\.npz: array 'sources' has 50 samples per source, the "
                                                 r"metadata says n_samples = 64"):
        SynergyModel.load(p)
    code, out, err = run(capsys, ["synergies", "refit", "--model", p, "--clip", "walk"])
    assert code == 1 and out == ""
    assert "array 'sources' has 50 samples" in one_line_error(err)


# The expected messages are built from the shipped arrays (their sizes change when the model is re-learned).
@pytest.mark.parametrize("key,bad,message", [
    ("cpg_svr1_support", lambda a: a[:, :1].copy(),
     lambda a: f"extras 'cpg_svr1_support' has shape ({len(a)}, 1), expected (n_sv, 2)"),
    ("cpg_svr0_support", lambda a: a.T.copy(),
     lambda a: f"extras 'cpg_svr0_support' has shape (2, {len(a)}), expected (n_sv, 2)"),
    ("cpg_svr3_support", lambda a: np.hstack([a, a]),
     lambda a: f"extras 'cpg_svr3_support' has shape ({len(a)}, 2), expected (n_sv, 1)"),
    ("cpg_svr2_dual", lambda a: a[:-1].copy(),
     lambda a: f"extras 'cpg_svr2_dual' has shape ({len(a) - 1},), expected ({len(a)},)"),
    ("cpg_svr0_scalars", lambda a: np.array([-1.0, a[1]]),
     lambda a: "extras 'cpg_svr0_scalars' must be (gamma > 0, intercept)"),
    ("cpg_periodic_index", lambda a: np.array([0, 1, 3]),
     lambda a: "extras 'cpg_periodic_index' [0, 1, 3] must name periodic sources (periodic: [0, 1, 2])"),
    ("cpg_svr1_dual", lambda a: np.where(np.arange(len(a)) == 5, np.nan, a),
     lambda a: "array 'extra_cpg_svr1_dual' has a non-finite value at index (5,)"),
])
def test_svr_maps_of_the_wrong_shape_are_refused(tmp_path, shipped, key, bad, message):
    extras = dict(shipped.extras)
    original = extras[key]
    extras[key] = bad(original)
    p = _saved(tmp_path, dataclasses.replace(shipped, extras=extras), "svr.npz")
    with pytest.raises(ModelArtifactError) as exc:
        SynergyModel.load(p)
    assert str(exc.value).startswith(f"{p}: ") and message(original) in str(exc.value)


def test_text_file_named_npz_gets_a_clear_message(tmp_path, capsys):
    p = tmp_path / "model.npz"
    p.write_text("sources: 3\nthis is not a model\n")
    with pytest.raises(ModelArtifactError) as exc:
        SynergyModel.load(p)
    msg = str(exc.value)
    assert msg == (f"{p}: not a readable .npz model artifact (a zip of arrays written by SynergyModel.save): "
                   f"a text file (it starts with 'sources: 3\\nthis is not a')")
    assert "pickle" not in msg
    code, _, err = run(capsys, ["bench", "controller", "--model", p, "--characters", "1", "--ticks", "1"])
    assert code == 1 and "a text file" in one_line_error(err) and "pickle" not in err
    for name, data, kind in [("empty.npz", b"", "an empty file"), ("one.npz", b"\x93NUMPY\x01\x00", "a single .npy array"),
                             ("bin.npz", b"\x00\x01\x02\x03", "a binary file that is not a zip archive")]:
        q = tmp_path / name
        q.write_bytes(data)
        with pytest.raises(ModelArtifactError, match=kind):
            SynergyModel.load(q)


def test_non_finite_or_non_numeric_arrays_are_refused(tmp_path, shipped):
    style = next(iter(shipped.styles.values()))
    w = style.weights.copy()
    w[2, 1] = np.inf
    bad = dataclasses.replace(shipped, styles={**shipped.styles, style.name: dataclasses.replace(style, weights=w)})
    # save() validates; write the arrays the way a corrupted copy would look
    p = tmp_path / "inf.npz"
    good = _saved(tmp_path, shipped, "good.npz")
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    k = [s.name for s in shipped.styles.values()].index(style.name)
    arrays[f"style{k}_weights"] = bad.styles[style.name].weights
    np.savez(p, **arrays)
    with pytest.raises(ModelArtifactError, match=rf"array 'style{k}_weights' has a non-finite value at index \(2, 1\)"):
        SynergyModel.load(p)
    arrays[f"style{k}_weights"] = np.array(["a", "b"])
    np.savez(p, **arrays)
    with pytest.raises(ModelArtifactError, match=rf"array 'style{k}_weights' has dtype <U1, expected numbers"):
        SynergyModel.load(p)


# --- scenario TOML -------------------------------------------------------------------------------
def _edit(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


SCENARIO_CASES = [
    ("negative k", _edit(LOCKSTEP, "k = 0.5", "k = -5"), "key 'coupling.k' = -5 must be >= 0"),
    ("negative alpha", _edit(LOCKSTEP, "alpha = 1.0", "alpha = -1.0"), "key 'coupling.alpha' = -1 must be >= 0"),
    ("dt 10", _edit(LOCKSTEP, "dt = 0.016666666666666666", "dt = 10"), "key 'dt' = 10 s is longer than 0.1 s"),
    ("too short", _edit(LOCKSTEP, "seconds = 25.0", "seconds = 0.1"), "key 'seconds' = 0.1 s gives fewer than 10 steps"),
    ("nan", _edit(LOCKSTEP, "spacing = 1.5", "spacing = nan"), "key 'crowd.spacing' has an invalid value nan"),
    ("inf", _edit(LOCKSTEP, "seconds = 25.0", "seconds = inf"), "key 'seconds' = inf is not a finite number"),
    ("huge crowd", _edit(LOCKSTEP, "followers = 8", "followers = 1000000"), "key 'crowd.followers' = 1000000 is more "
                                                                            "than 1000"),
    ("unknown top key", _edit(LOCKSTEP, "seed = 0", "seed = 0\nsecond = 3"), "unknown key 'second'"),
    ("unknown section key", _edit(LOCKSTEP, "k = 0.5", "k = 0.5\nbeta = 2"), "unknown key 'coupling.beta'"),
    ("unknown section", LOCKSTEP + "\n[coupling2]\nk = 1\n", "unknown key 'coupling2'"),
    ("wrong type", _edit(LOCKSTEP, "followers = 8", 'followers = "8"'), "key 'crowd.followers' must be an integer"),
]


@pytest.mark.parametrize("label,text,message", SCENARIO_CASES, ids=[c[0] for c in SCENARIO_CASES])
def test_scenario_errors_name_the_file_and_the_key(tmp_path, capsys, label, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        sc.load_scenario(p)
    assert str(exc.value).startswith(f"{p}: ") and message in str(exc.value)
    code, out, err = run(capsys, ["crowd", p, "--json"])
    assert code == 1 and out == ""
    assert message in one_line_error(err)


def test_binary_scenario_file_is_a_scenario_error(tmp_path):
    for name, data, message in [("bin.toml", b"\x00\x01\x02", "a binary file, not a scenario TOML file"),
                                ("latin.toml", "name = 'caf\xe9'".encode("latin-1"), "not UTF-8 text (byte 11")]:
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(ScenarioError) as exc:
            sc.load_scenario(p)
        assert str(exc.value).startswith(f"{p}: ") and message in str(exc.value)


def test_shipped_scenarios_pass_the_checks():
    names = sc.list_scenarios()
    assert len(names) == 9  # lockstep, emotion_groups, soldiers, folk_dance, folk_dance_return, father_son, pca_vs_sources, arm_raise, sync_topologies
    for name in names:
        cfg = sc.load_scenario(name)
        assert 0 < cfg.dt <= 0.1 and cfg.seconds >= 10 * cfg.dt


# --- adjacency matrices --------------------------------------------------------------------------
@pytest.mark.parametrize("name,data,message", [
    ("obj.json", b'{"k": [[0, 1], [1, 0]]}', "JSON must be a list of rows (a list of lists of numbers), got dict"),
    ("str.json", b'[[0, 1], [1, "x"]]', "entry [1, 1] = 'x' is not a number"),
    ("ragged.json", b"[[0, 1], [1]]", "JSON rows of different lengths [2, 1]"),
    ("broken.json", b"[[0, 1], [1", "not valid JSON"),
    ("bin.csv", b"\xff\xfe\x00", "not UTF-8 text (byte 0)"),
    ("words.csv", b"0,a\nb,0\n", "not a numeric CSV / whitespace table"),
    ("square.csv", b"0,1,2\n1,0,2\n", "need a square (n, n) matrix, got shape (2, 3)"),
    ("nan.csv", b"0,nan\n1,0\n", "entry [0, 1] is not finite"),
    ("text.npy", b"0,1\n1,0\n", "not a readable .npy array of numbers"),
])
def test_adjacency_matrix_errors_name_the_file(tmp_path, capsys, name, data, message):
    p = tmp_path / name
    p.write_bytes(data)
    code, out, err = run(capsys, ["contraction", "--adjacency", p])
    assert code == 1 and out == ""
    line = one_line_error(err)
    assert f"adjacency matrix {p}" in line and message in line


# --- strict JSON output --------------------------------------------------------------------------
def test_json_output_has_no_nan_tokens(capsys):
    """A 1 s kinematic walk has no propagation speed (NaN): it is written as null, with a warning."""
    with pytest.warns(UserWarning, match=r"JSON output: non-finite value\(s\) written as null: "
                                         r"propagation_speed_mps \(nan\)"):
        code, out, err = run(capsys, ["play", "--kinematic", "--seconds", "1", "--json"])
    assert code == 0

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    doc = json.loads(out, parse_constant=refuse)
    assert doc["propagation_speed_mps"] is None and doc["mode"] == "kinematic"
    assert math.isfinite(doc["distance_m"])
