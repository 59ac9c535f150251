import builtins
import importlib
import inspect
import json
import os
import pkgutil
import re
import subprocess
import sys
import warnings

import pytest

from synergait import cli, paths
from synergait.errors import SynergaitError, UsageError


def test_help_lists_registered_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "synergait" in out


def test_no_command_prints_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_resolve_clip_by_name_and_path(tmp_path):
    walk = paths.resolve_clip("walk")
    assert walk.name == "walk.txt" and walk.is_file()
    own = tmp_path / "mine.txt"
    own.write_text("{}")
    assert paths.resolve_clip(own) == own


def test_resolve_clip_unknown_names_the_clip_and_lists_shipped():
    with pytest.raises(FileNotFoundError, match=r"'no_such_clip'.*shipped: .*walk"):
        paths.resolve_clip("no_such_clip")


def test_shipped_clips_and_provenance_are_installed():
    names = sorted(p.stem for p in paths.MOCAP_DIR.glob("*.txt"))
    assert names == ["jump", "kick", "punch", "turn_left0", "turn_left1", "turn_right0", "turn_right1",
                     "walk", "walk_forward"]
    assert (paths.MOCAP_DIR / "PROVENANCE.md").is_file()


# --- error handling: exception roots, exit codes, --debug ------------------------------------------
def _exception_classes(package: str) -> dict[str, type]:
    pkg = importlib.import_module(package)
    found = {}
    for info in pkgutil.iter_modules(pkg.__path__):
        module = importlib.import_module(f"{package}.{info.name}")
        for name, obj in vars(module).items():
            if (inspect.isclass(obj) and issubclass(obj, Exception) and not issubclass(obj, Warning)
                    and obj.__module__ == module.__name__):
                found[f"{module.__name__}.{name}"] = obj
    return found


def test_one_exception_root_per_package():
    from synergait.controllers.errors import ControllerError
    from synergait.learning.errors import LearningError
    from synergait.mjcf.errors import MjcfError

    roots = {"synergait.learning": LearningError, "synergait.controllers": ControllerError,
             "synergait.mjcf": MjcfError}
    for package, root in roots.items():
        classes = _exception_classes(package)
        assert issubclass(root, SynergaitError)
        outside = sorted(n for n, c in classes.items() if not issubclass(c, root) and not n.endswith("._Stop"))
        assert outside == [], package
    controllers = _exception_classes("synergait.controllers")
    assert len(controllers) >= 14  # the root and the 13 classes that had none (and any added since)
    names = [n.rsplit(".", 1)[1] for n in controllers]
    assert "ReferenceError" not in names and "GaitReferenceError" in names
    shadowing = [n for pkg in roots for n in _exception_classes(pkg) if hasattr(builtins, n.rsplit(".", 1)[1])]
    assert shadowing == []


def _bad_gains(tmp_path):
    p = tmp_path / "g.json"
    p.write_text(json.dumps({"gains": {"lean": "x"}}))
    return p


def test_library_error_is_one_line_exit_1_and_debug_shows_the_traceback(tmp_path, capsys):
    from synergait.controllers.balance import GainsFileError

    p = _bad_gains(tmp_path)
    assert cli.main(["play", "--physics", "--gains", str(p)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"synergait: error: {p}: key 'gains.lean'")
    with pytest.raises(GainsFileError, match="key 'gains.lean'"):
        cli.main(["--debug", "play", "--physics", "--gains", str(p)])
    with pytest.raises(GainsFileError):  # --debug anywhere on the line
        cli.main(["play", "--physics", "--gains", str(p), "--debug"])


def test_usage_error_from_a_check_exits_2_and_debug_raises_it(capsys):
    assert cli.main(["bench", "convergence", "--n-min", "5", "--n-max", "3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: synergait bench convergence")
    assert err.strip().splitlines()[-1] == "synergait bench convergence: error: --n-min 5 must be <= --n-max 3"
    with pytest.raises(UsageError, match="--n-min 5 must be <= --n-max 3"):
        cli.main(["bench", "convergence", "--n-min", "5", "--n-max", "3", "--debug"])


def test_unexpected_exception_is_one_line_naming_its_type(monkeypatch, capsys):
    from synergait.commands import contraction

    def broken(args):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(contraction, "certificate_dict", broken)
    assert cli.main(["contraction"]) == 1
    err = capsys.readouterr().err
    assert err == ("synergait: error: unexpected ZeroDivisionError: float division by zero "
                   "(rerun with --debug for the traceback)\n")
    with pytest.raises(ZeroDivisionError):
        cli.main(["contraction", "--debug"])


def test_exit_codes_of_the_installed_command(tmp_path):
    """The real process: 2 for a bad option, 1 for a bad file, no traceback; --debug prints it."""
    def synergait(*argv, env=None):
        return subprocess.run([sys.executable, "-m", "synergait", *map(str, argv)], capture_output=True, text=True,
                              timeout=120, env=env)

    r = synergait("play", "--physics", "--seconds", "nan")
    assert r.returncode == 2 and "argument --seconds: must be a finite number" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    p = _bad_gains(tmp_path)
    r = synergait("play", "--physics", "--gains", p)
    assert r.returncode == 1 and r.stderr.startswith(f"synergait: error: {p}: key 'gains.lean'")
    assert "Traceback" not in r.stderr
    r = synergait("play", "--physics", "--gains", p, env={**os.environ, "SYNERGAIT_DEBUG": "1"})
    assert r.returncode == 1 and "Traceback (most recent call last)" in r.stderr and "GainsFileError" in r.stderr


def test_strict_json_maps_non_finite_to_null_with_a_warning(tmp_path):
    import numpy as np

    from synergait.output import NonFiniteOutputWarning, to_json, write_json

    doc = {"a": float("nan"), "b": [1.0, float("inf")], "c": np.float64(2.5), "d": np.array([1, 2]), "e": np.bool_(True),
           "f": {"g": -np.inf}}
    with pytest.warns(NonFiniteOutputWarning, match=r"metrics: non-finite value\(s\) written as null: a \(nan\), "
                                                    r"b\[1\] \(inf\), f\.g \(-inf\)"):
        text = to_json(doc, what="metrics")
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": 2.5, "d": [1, 2], "e": True, "f": {"g": None}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert to_json({"x": 1.0}, indent=None) == '{"x": 1.0}'
    with pytest.warns(NonFiniteOutputWarning, match=str(tmp_path / "m.json")):
        write_json(tmp_path / "m.json", {"x": float("nan")})
    assert json.loads((tmp_path / "m.json").read_text()) == {"x": None}


def test_cli_types_bounds_and_messages():
    import argparse

    from synergait import cli_types as ct

    assert ct.seconds()("2.5") == 2.5 and ct.integer(1, 3)("3") == 3 and ct.size(640, 480)(" 320 X 240 ") == "320x240"
    assert ct.name_value()(" stop = on ") == ("stop", "on") and ct.name_value()("a=b=c") == ("a", "b=c")
    for bad in ("stop", "=on", "stop=", " = "):
        with pytest.raises(argparse.ArgumentTypeError, match="must be NAME=VALUE"):
            ct.name_value()(bad)
    assert ct.parse_size("640x360") == (640, 360)
    for fn, text, msg in [(ct.positive_float, "0", "must be a finite number > 0, got '0'"),
                          (ct.nonneg_int, "-1", "must be an integer >= 0, got '-1'"),
                          (ct.real(0, 1, hi_open=True), "1", "must be a finite number in [0, 1), got '1'"),
                          (ct.choice_list(("a", "b")), "a,c", "unknown item 'c' in 'a,c' (choose from a, b)")]:
        with pytest.raises(argparse.ArgumentTypeError, match=re.escape(msg)):
            fn(text)
