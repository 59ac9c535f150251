"""Bad command-line options: every one is refused at parse time (exit code 2), in one line that
names the option, without a traceback -- before any file, device or GL context is opened.

The CLI runs in-process (``synergait.cli.main``). The hardware commands (``emulate``, ``deploy``)
are checked by their own tests (test_deploy.py / test_emulator.py).
"""

import argparse

import pytest

from synergait import cli
from synergait.paths import DATA_DIR

HARDWARE_COMMANDS = {"emulate", "deploy"}


def run(capsys, argv):
    code = cli.main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def assert_one_line_error(err: str, *expected: str) -> str:
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("synergait") and ": error: " in last, err
    for text in expected:
        assert text in last, (text, last)
    return last


# --- every case named in the issue, and the same kinds for every command ------------------------
USAGE_CASES = [
    # play
    (["play", "--physics", "--seconds", "0"], "argument --seconds: must be a finite number in [0.5, 86400], got '0'"),
    (["play", "--physics", "--seconds", "-5"], "argument --seconds: must be a finite number in [0.5, 86400], got '-5'"),
    (["play", "--kinematic", "--seconds", "0.01"], "argument --seconds: must be a finite number in [0.5, 86400]"),
    (["play", "--physics", "--seconds", "nan"], "argument --seconds: must be a finite number"),
    (["play", "--physics", "--seconds", "inf"], "argument --seconds: must be a finite number"),
    (["play", "--physics", "--seconds", "1e9"], "argument --seconds: must be a finite number in [0.5, 86400]"),
    (["play", "--physics", "--seconds", "ten"], "argument --seconds: must be a finite number in [0.5, 86400], got 'ten'"),
    (["play", "--physics", "--characters", "0"], "argument --characters: must be an integer in [1, 100], got '0'"),
    (["play", "--physics", "--characters", "1.5"], "argument --characters: must be an integer"),
    (["play", "--kinematic", "--fps", "0"], "argument --fps: must be an integer in [5, 240], got '0'"),
    (["play", "--physics", "--video", "v.mp4", "--size", "640by480"], "argument --size: must be WIDTHxHEIGHT"),
    (["play", "--physics", "--video", "v.mp4", "--size", "4000x3000"], "argument --size: must be at least 16x16 and "
                                                                      "at most 640x480"),
    (["play", "--physics", "--init-noise", "-5"], "argument --init-noise: must be a finite number in [0, 50], got '-5'"),
    (["play", "--physics", "--seed", "-1"], "argument --seed: must be an integer in [0, 4294967295]"),
    (["play", "--physics", "--clip", "moonwalk"], "argument --clip: clip 'moonwalk': no such file"),
    (["play", "--physics", "--gains", "no/such/gains.json"], "argument --gains: balance gains file 'no/such/gains.json' "
                                                             "does not exist"),
    (["play", "--physics", "--video", "no/such/dir/walk.mp4"], "argument --video: cannot write 'no/such/dir/walk.mp4': "
                                                               "folder 'no/such/dir' does not exist"),
    (["play", "--physics", "--video", "walk.avi"], "argument --video: 'walk.avi' must end in .mp4"),
    (["play", "--physics", "--kinematic"], "choose --physics or --kinematic, not both"),
    (["play", "--physics", "--viewer", "--video", "v.mp4"], "choose --viewer or --video, not both"),
    (["play", "--physics", "--reference", "pattern"], "--reference pattern is for --robot servo_biped"),
    (["play", "--robot", "servo_biped", "--physics", "--reference", "clip"], "--reference clip is for the humanoid"),
    (["play", "--robot", "servo_biped", "--physics", "--characters", "2"], "--characters has no effect in servo biped "
                                                                           "physics mode"),
    (["play", "--robot", "servo_biped", "--physics", "--video", "v.mp4"], "--viewer / --video are not available"),
    (["play", "--robot", "servo_biped"], "--robot servo_biped needs --physics"),
    (["play", "--kinematic", "--characters", "3"], "--characters has no effect in --kinematic mode"),
    (["play", "--kinematic", "--gains", DATA_DIR / "balance_gains.json"], "--gains has no effect in --kinematic mode"),
    (["play", "--physics", "--size", "320x240"], "--size needs --video"),
    (["play", "--physics", "--fps", "60"], "--fps needs --video"),
    (["play"], "clip playback (neither --physics nor --kinematic) needs --viewer or --video"),
    (["play", "--kinematic", "--cycle", "auto:0"], "argument --cycle: expected auto:N with N >= 1 cycles to average"),
    (["play", "--kinematic", "--mapping", "no_such_map.toml"], "argument --mapping: mapping file 'no_such_map.toml' "
                                                               "does not exist"),
    (["play", "--physics", "--bvh", "walk.txt"], "argument --bvh: 'walk.txt' must end in .bvh"),
    (["play", "--physics", "--bvh", "no/such/dir/walk.bvh"], "argument --bvh: cannot write"),
    # tune, mocap
    (["tune", "--evals", "0"], "argument --evals: must be an integer in [1, 100000], got '0'"),
    (["tune", "--seconds", "nan"], "argument --seconds: must be a finite number"),
    (["tune", "--push", "1:2"], "argument --push: must be 3 finite numbers separated by ':', got '1:2'"),
    (["tune", "--turn", "3:90:9"], "argument --turn: must be 2 or more finite numbers separated by ':' (an even count)"),
    (["tune", "--speed", "5:inf"], "argument --speed: must be 2 finite numbers separated by ':'"),
    (["tune", "--set", "lean=nan"], "argument --set: lean: must be a finite number, got 'nan'"),
    (["tune", "--set", "lan=1"], "argument --set: unknown name 'lan' (did you mean 'lean'?)"),
    (["tune", "--params", "torso_kp_pich"], "argument --params: unknown balance gain 'torso_kp_pich' (did you mean "
                                            "'torso_kp_pitch'?)"),
    (["tune", "--workers", "-1"], "argument --workers: must be an integer in [0, 4096], got '-1'"),
    (["tune", "--popsize", "1"], "argument --popsize: must be an integer in [2, 10000]"),
    (["tune", "--start", "no_such_gains.json"], "argument --start: gains file 'no_such_gains.json' does not exist"),
    (["tune", "--gains-out", "no/such/dir/g.json"], "argument --gains-out: cannot write"),
    (["tune", "--out", "no/such/dir/t.jsonl"], "argument --out: cannot write"),
    (["mocap", "inspect", "no_such.bvh"], "argument FILE.bvh: BVH file 'no_such.bvh' does not exist"),
    (["mocap", "inspect", DATA_DIR / "balance_gains.json", "--cycle", "x"], "argument --cycle: expected 'auto'"),
    # bench
    (["bench", "crowd_seeds", "--scenario", "nope"], "argument --scenario: scenario 'nope': no such file"),
    (["bench", "crowd_seeds", "--seconds", "0"], "argument --seconds: must be a finite number in [0.5, 86400]"),
    (["bench", "crowd_seeds", "--seeds", "1", "-2"], "argument --seeds: must be an integer in [0, 4294967295]"),
    (["bench", "crowd_seeds", "--compare-to", "no_such.json"], "argument --compare-to: crowd_seeds result "
                                                               "'no_such.json' does not exist"),
    (["bench", "tune_scaling", "--sigma", "0"], "argument --sigma: must be a finite number in (0, 10], got '0'"),
    (["bench", "push", "--workers", "x"], "argument --workers: must be an integer"),
    (["bench", "morph", "--styles", "walk", "punch"], "argument --styles: invalid choice: 'punch'"),
    (["play", "--physics", "--cycle", "auto", "--seconds", "1"],
     "--cycle is for a BVH --clip (got --clip walk, the default)"),
    (["bench", "convergence", "--out", "no/such/dir/c.jsonl"], "argument --out: cannot write"),
    (["bench", "controller", "--characters", "0"], "argument --characters: must be an integer in [1, 100000], got '0'"),
    (["bench", "controller", "--characters", "10", "-3"], "argument --characters: must be an integer"),
    (["bench", "controller", "--ticks", "0"], "argument --ticks: must be an integer in [1, 1000000], got '0'"),
    (["bench", "controller", "--repeats", "0"], "argument --repeats: must be an integer"),
    (["bench", "controller", "--dt", "0"], "argument --dt: must be a finite number in (0, 0.1]"),
    (["bench", "controller", "--model", "no_such_model.npz"], "argument --model: model file 'no_such_model.npz' does "
                                                              "not exist"),
    (["bench", "crowd_scale", "--characters", "0"], "argument --characters: must be an integer in [1, 100000]"),
    (["bench", "crowd_scale", "--ticks", "-1"], "argument --ticks: must be an integer"),
    (["bench", "crossing", "--agents", "1"], "argument --agents: must be an integer in [2, 1000], got '1'"),
    (["bench", "crossing", "--scenarios", "circle,square"], "argument --scenarios: unknown item 'square'"),
    (["bench", "crossing", "--time-factor", "0.5"], "argument --time-factor: must be a finite number in [1, 100]"),
    (["bench", "convergence", "--n-min", "5", "--n-max", "3"], "--n-min 5 must be <= --n-max 3"),
    (["bench", "convergence", "--n-min", "1"], "argument --n-min: must be an integer in [2, 1000]"),
    (["bench", "convergence", "--graphs", "ring,moebius"], "argument --graphs: unknown item 'moebius'"),
    (["bench", "convergence", "--k-factors", "1,,2"], "argument --k-factors: must be a comma-separated list"),
    (["bench", "convergence", "--k-values", "1,-2"], "argument --k-values: item '-2' of '1,-2': must be a finite "
                                                     "number > 0"),
    (["bench", "convergence", "--runs", "0"], "argument --runs: must be an integer"),
    (["bench", "convergence", "--dt", "0.1", "--t-end", "0.05"], "--dt 0.1 must be < --t-end 0.05"),
    (["bench", "fit", "--sources", "0"], "argument --sources: must be an integer in [1, 20]"),
    (["bench", "fit", "--samples", "4"], "argument --samples: must be an integer in [8, 4096]"),
    (["bench", "perturbation", "--k", "nan"], "argument --k: must be a finite number"),
    (["bench", "perturbation", "--noise-cycles", "0"], "argument --noise-cycles: must be a finite number"),
    (["bench", "push", "--iterations", "0"], "argument --iterations: must be an integer in [1, 30]"),
    (["bench", "push", "--before", "-1"], "argument --before: must be a finite number"),
    (["bench", "push", "--directions", "up"], "argument --directions: invalid choice: 'up'"),
    (["bench", "steer", "--seconds", "0"], "argument --seconds: must be a finite number in [0.5, 86400]"),
    (["bench", "biped", "--push-seconds", "0.1"], "argument --push-seconds: must be a finite number in [0.5, 86400]"),
    (["bench", "perturbation", "--oscillator", "-1"], "argument --oscillator: must be an integer in [0, 63]"),
    (["bench", "steer", "--turn-left", "moonwalk"], "argument --turn-left: clip 'moonwalk'"),
    (["bench", "biped", "--seeds", "0"], "argument --seeds: must be an integer in [1, 100]"),
    (["bench", "biped", "--impulses", "0.1,abc"], "argument --impulses: item 'abc' of '0.1,abc'"),
    (["bench", "biped", "--references", "pattern,moonwalk"], "argument --references: item 'moonwalk'"),
    (["bench", "biped", "--push-at", "9"], "--push-at 9 must be < --push-seconds 8"),
    (["bench", "reconstruction", "--style", "moonwalk"], "argument --style: 'moonwalk' is not a shipped gait"),
    (["bench", "reconstruction", "--ticks-per-sample", "0"], "argument --ticks-per-sample: must be an integer"),
    # crowd
    (["crowd", "lockstep", "--seconds", "0"], "argument --seconds: must be a finite number in (0, 86400], got '0'"),
    (["crowd", "lockstep", "--seconds", "-5"], "argument --seconds: must be a finite number in (0, 86400], got '-5'"),
    (["crowd", "lockstep", "--physics", "--seconds", "0"], "argument --seconds: must be a finite number"),
    (["crowd", "lockstep", "--seconds", "nan"], "argument --seconds: must be a finite number"),
    (["crowd", "lockstep", "--seconds", "0.05"], "--seconds 0.05 gives fewer than 10 steps of the scenario's dt"),
    (["crowd", "lockstep", "--video", "no/such/dir/c.mp4"], "argument --video: cannot write"),
    (["crowd", "lockstep", "--video", "c.mp4", "--size", "9999x10"], "argument --size: must be at least 16x16"),
    (["crowd", "lockstep", "--video", "c.mp4", "--fps", "0"], "argument --fps: must be an integer in [5, 120]"),
    (["crowd", "lockstep", "--fps", "24"], "--fps needs --video"),
    (["crowd", "lockstep", "--viewer", "--video", "c.mp4"], "choose --viewer or --video, not both"),
    (["crowd", "no_such_scenario"], "argument scenario: scenario 'no_such_scenario': no such file"),
    (["crowd"], "a SCENARIO is required (see --list)"),
    (["crowd", "--list", "lockstep"], "--list takes no scenario or run options"),
    # contraction
    (["contraction", "--n", "0"], "argument --n: must be an integer in [1, 2000], got '0'"),
    (["contraction", "--k", "nan"], "argument --k: must be a finite number"),
    (["contraction", "--k", "inf"], "argument --k: must be a finite number"),
    (["contraction", "--graph", "ring", "--n", "1"], "--n 1: --graph ring needs at least 2 characters"),
    (["contraction", "--graph", "ring", "--alpha", "1"], "--alpha is for --graph leader only"),
    (["contraction", "--graph", "chain", "--group", "ring"], "--group is for --graph leader only"),
    (["contraction", "--adjacency", "no_such_matrix.csv"], "argument --adjacency: adjacency matrix "
                                                           "'no_such_matrix.csv' does not exist"),
    # synergies
    (["synergies", "learn", "--sources", "0", "--out", "m.npz"], "argument --sources: must be an integer in [1, 20]"),
    (["synergies", "learn", "--out", "model.txt"], "argument --out: 'model.txt' must end in .npz"),
    (["synergies", "learn", "--out", "no/such/dir/m.npz"], "argument --out: cannot write 'no/such/dir/m.npz'"),
    (["synergies", "learn", "--out", "m.npz", "--samples", "4"], "argument --samples: must be an integer in [8, 4096]"),
    (["synergies", "learn", "--out", "m.npz", "--harmonics", "40"], "--harmonics 40 must be < 32 (half of --samples 64)"),
    (["synergies", "learn", "--out", "m.npz", "--restarts", "0"], "argument --restarts: must be an integer"),
    (["synergies", "learn", "--out", "m.npz", "--clips", "walk", "moonwalk"], "argument --clips: clip 'moonwalk'"),
    (["synergies", "refit", "--model", "no_such.npz", "--clip", "walk"], "argument --model: model file 'no_such.npz' "
                                                                         "does not exist"),
    (["synergies", "refit", "--model", DATA_DIR / "synergy_model.npz", "--clip", "moonwalk"], "argument --clip"),
    (["synergies", "compare", "--max-sources", "0"], "argument --max-sources: must be an integer in [1, 20]"),
    (["synergies", "compare", "--plot", "q.gif"], "argument --plot: 'q.gif' must end in .png or .pdf or .svg"),
    (["synergies", "compare", "--plot", "no/such/dir/q.png"], "argument --plot: cannot write"),
]


@pytest.mark.parametrize("argv,message", USAGE_CASES, ids=[" ".join(map(str, a)) for a, _ in USAGE_CASES])
def test_bad_option_is_a_one_line_usage_error(capsys, argv, message):
    code, out, err = run(capsys, argv)
    assert code == 2
    assert out == ""
    assert_one_line_error(err, message)


def test_output_that_is_a_folder_is_refused(capsys, tmp_path):
    code, _, err = run(capsys, ["play", "--physics", "--video", tmp_path])
    assert code == 2
    assert_one_line_error(err, "argument --video:", "must end in .mp4")
    folder = tmp_path / "x.mp4"
    folder.mkdir()
    code, _, err = run(capsys, ["play", "--physics", "--video", folder])
    assert code == 2
    assert_one_line_error(err, f"argument --video: '{folder}' is a folder")


def test_output_folder_under_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    code, _, err = run(capsys, ["bench", "convergence", "--out-dir", f / "sub"])
    assert code == 2
    assert_one_line_error(err, f"argument --out-dir: cannot create folder '{f / 'sub'}': '{f}' is a file")


def test_binary_clip_or_scenario_file_is_refused_at_parse_time(capsys, tmp_path):
    binary = tmp_path / "clip.txt"
    binary.write_bytes(b"\x00\x01\x02\xff")
    code, _, err = run(capsys, ["play", "--physics", "--clip", binary])
    assert code == 2
    assert_one_line_error(err, f"argument --clip: '{binary}' is a binary file, not text")
    latin = tmp_path / "s.toml"
    latin.write_bytes("name = 'caf\xe9'\n".encode("latin-1"))
    code, _, err = run(capsys, ["crowd", latin])
    assert code == 2
    assert_one_line_error(err, f"argument scenario: '{latin}' is not UTF-8 text (byte 11")


def test_contraction_adjacency_with_graph_options_is_refused(capsys, tmp_path):
    m = tmp_path / "k.json"
    m.write_text("[[0, 1], [1, 0]]")
    code, _, err = run(capsys, ["contraction", "--adjacency", m, "--k", "1"])
    assert code == 2
    assert_one_line_error(err, "--adjacency gives the whole gain matrix; it cannot be combined with --k")
    code, _, err = run(capsys, ["contraction", "--adjacency", m, "--graph", "ring", "--n", "4"])
    assert code == 2
    assert_one_line_error(err, "cannot be combined with --graph, --n")
    assert run(capsys, ["contraction", "--adjacency", m, "--json"])[0] == 0


# --- systematic: every option of every command ---------------------------------------------------
def _options():
    def walk(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    if name not in HARDWARE_COMMANDS:
                        yield from walk(sub, path + [name])
            elif action.option_strings and action.nargs != 0 and not isinstance(
                    action, (argparse._HelpAction, argparse._VersionAction)):
                yield path, action

    return list(walk(cli.build_parser(), []))


OPTIONS = _options()
NUMERIC = [(p, a) for p, a in OPTIONS if getattr(a.type, "__name__", "") in ("real", "integer", "seconds")]


def test_every_option_that_takes_a_value_has_a_type_or_choices():
    untyped = [f"{' '.join(p)} {a.option_strings[0]}" for p, a in OPTIONS if a.type is None and a.choices is None]
    assert untyped == []
    assert len(OPTIONS) >= 140 and len(NUMERIC) >= 75  # the walk found the commands' options


@pytest.mark.parametrize("path,action", OPTIONS, ids=[f"{' '.join(p)} {a.option_strings[0]}" for p, a in OPTIONS])
def test_every_option_refuses_an_empty_value(capsys, path, action):
    code, _, err = run(capsys, path + [f"{action.option_strings[0]}="])
    assert code == 2
    assert_one_line_error(err, f"argument {'/'.join(action.option_strings)}:")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "1e400", "12abc"])
@pytest.mark.parametrize("path,action", NUMERIC, ids=[f"{' '.join(p)} {a.option_strings[0]}" for p, a in NUMERIC])
def test_every_numeric_option_refuses_non_finite_and_non_numbers(capsys, path, action, bad):
    code, _, err = run(capsys, path + [f"{action.option_strings[0]}={bad}"])
    assert code == 2
    assert_one_line_error(err, f"argument {'/'.join(action.option_strings)}: must be", repr(bad))


@pytest.mark.parametrize("argv", [["crowd", "lockstep", "--video", "c.mp4"], ["crowd", "soldiers", "--physics", "--video",
                                                                          "c.mp4"]])
def test_video_without_the_mp4_writer_is_refused_before_the_run(capsys, monkeypatch, argv):
    import importlib.util

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "imageio_ffmpeg" else real_find_spec(name, *a))
    code, out, err = run(capsys, argv)
    assert code == 2 and out == ""
    assert_one_line_error(err, "--video needs the optional package imageio-ffmpeg (pip install 'synergait[video]')")
