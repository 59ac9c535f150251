"""Gain tuning: pycma's CMA-ES over the rollout objective, on a local Ray instance and in one process
(equal rows for a seeded run), the bounds handling, replay of a results file into ask/tell, and
the tune command (its SIGINT-and-resume test is in test_tuning_resume.py)."""

import json
from pathlib import Path

import numpy as np
import pytest

from synergait import cli
from synergait.controllers import balance, sweeps, tuning
from synergait.controllers.balance import load_gains
from synergait.controllers.sweeps import ResultsFile, ResultsFileError

SETTINGS = tuning.RolloutSettings(seconds=0.6, seeds=(0, 1))  # two rollouts (Ray tasks) per evaluation
NAMES = ["torso_kp_pitch", "lean", "vf_kv_sag", "swing_knee_lift", "ip_sag"]


def objective():
    return tuning.Objective(balance.load_gains().to_dict(), SETTINGS)


def strip(row):
    return {k: v for k, v in row.items() if k not in ("wall_s", "cpu_s", "worker")}


@pytest.fixture(scope="module")
def local_run():
    return tuning.tune(objective(), NAMES, evals=7, seed=3, sigma0=0.3, popsize=3, progress=False)


def test_local_ray_rows_equal_the_single_process_rows(local_run, tmp_path):
    pytest.importorskip("ray")
    with sweeps.RayBackend(workers=2) as backend, ResultsFile(tmp_path / "r.jsonl") as res:
        remote = tuning.tune(objective(), NAMES, evals=7, seed=3, sigma0=0.3, popsize=3, backend=backend,
                             results=res, progress=False)
    assert [strip(r) for r in remote.rows] == [strip(r) for r in local_run.rows]
    assert remote.best["eval"] == local_run.best["eval"]
    assert (remote.evaluated, remote.resumed) == (7, 0)
    assert all(len(r["metrics"]["rollouts"]) == 2 and r["seed"] == [0, 1] for r in remote.rows)
    assert sorted(json.loads(s)["eval"] for s in (tmp_path / "r.jsonl").read_text().splitlines()) == list(range(7))


def test_seeded_run_repeats_and_seed_matters(local_run):
    again = tuning.tune(objective(), NAMES, evals=4, seed=3, sigma0=0.3, popsize=3, progress=False)
    assert [strip(r) for r in again.rows] == [strip(r) for r in local_run.rows[:4]]
    other = tuning.tune(objective(), NAMES, evals=4, seed=4, sigma0=0.3, popsize=3, progress=False)
    assert other.rows[0]["params"] == local_run.rows[0]["params"]  # eval 0: the start point
    assert other.rows[1]["x"] != local_run.rows[1]["x"]


def test_candidates_are_clipped_to_the_bounds_and_the_sample_is_what_is_told(local_run):
    lo = np.array([tuning.SPACE[k][0] for k in NAMES])
    hi = np.array([tuning.SPACE[k][1] for k in NAMES])
    outside = 0
    for row in local_run.rows[1:]:
        x = np.array(row["x"])
        p = np.array([row["params"][k] for k in NAMES])
        np.testing.assert_allclose(p, lo + np.clip(x, 0, 1) * (hi - lo), rtol=0, atol=1e-12)
        assert np.all((p >= lo) & (p <= hi))
        outside += int(np.sum((x < 0) | (x > 1)))
    assert outside > 0  # vf_kv_sag starts on its lower bound: sigma 0.3 samples past it
    assert local_run.best["score"] == max(r["score"] for r in local_run.rows)


def test_resume_replays_the_file_into_ask_tell(local_run, tmp_path):
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as res:  # first 5 of 7: the start point, one generation of 3, one of the next
        part = tuning.tune(objective(), NAMES, evals=5, seed=3, sigma0=0.3, popsize=3, results=res, progress=False)
    assert [strip(r) for r in part.rows] == [strip(r) for r in local_run.rows[:5]]
    with ResultsFile(path, resume=True) as res:
        full = tuning.tune(objective(), NAMES, evals=7, seed=3, sigma0=0.3, popsize=3, results=res, progress=False)
    assert (full.resumed, full.evaluated) == (5, 2)
    assert [strip(r) for r in full.rows] == [strip(r) for r in local_run.rows]
    with ResultsFile(path, resume=True) as res:
        with pytest.raises(ResultsFileError, match=r"r\.jsonl line 1 \(eval 0\): written by another sweep"):
            tuning.tune(objective(), NAMES, evals=7, seed=3, sigma0=0.2, popsize=3, results=res, progress=False)


def test_unknown_parameter_is_named():
    with pytest.raises(ValueError, match="--params: no_such_gain not tunable"):
        tuning.tune(objective(), ["no_such_gain"], evals=1, progress=False)


def test_tune_command_json_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "t.jsonl"
    gains = tmp_path / "g.json"
    argv = ["tune", "--evals", "3", "--popsize", "2", "--workers", "0", "--seconds", "0.5", "--params", *NAMES[:2],
            "--out", str(out), "--gains-out", str(gains), "--no-progress", "--json"]
    assert cli.main(argv) == 0
    s = json.loads(capsys.readouterr().out)
    assert (s["backend"], s["workers"], s["evals"], s["evaluated"]) == ("local", 0, 3, 3)
    assert s["optimiser"].startswith("pycma ")
    assert len(out.read_text().splitlines()) == 3
    doc = json.loads(gains.read_text())
    assert doc["eval"] == s["best"]["eval"] and doc["score"] == s["best"]["score"]
    assert balance.load_gains(gains).lean == pytest.approx(s["best"]["params"]["lean"], abs=0)
    assert cli.main(argv) == 1
    assert "already holds evaluations; pass --resume" in capsys.readouterr().err


def test_module_entry_writes_the_gains_file(tmp_path, capsys):
    g = tmp_path / "g.json"
    assert tuning.main(["--evals", "1", "--workers", "0", "--seconds", "0.5", "--out", str(g), "--no-progress"]) == 0
    doc = json.loads(g.read_text())
    assert doc["command"].startswith("nice -n 10 .venv/bin/python -m synergait.controllers.tuning --evals 1")
    assert doc["eval"] == 0 and json.loads(capsys.readouterr().out)["evals"] == 1



def test_objective_split_into_rollouts_equals_evaluate_at_once():
    st = tuning.RolloutSettings(seconds=1.0, seeds=(0, 2), pushes=((0.5, 5.0, 0.0),), speeds=((0.5, 1.2),))
    obj = tuning.Objective(balance.load_gains().to_dict(), st)
    params = {"lean": 0.02, "ip_sag": 0.9}
    assert len(obj.parts(params)) == 4
    score, metrics = tuning.evaluate(obj.gains(params), 1.0, [0, 2], st.init_noise, clip="walk",
                                     pushes=[(0.5, 5.0, 0.0)], speeds=[(0.5, 1.2)], reference="cpg")
    split = obj(params)
    assert split.score == score and split.metrics["rollouts"] == metrics
    with sweeps.Sweep(obj, sweeps.LocalBackend(), progress=False) as sw:
        row = sw.run([sweeps.Task(0, params, [0, 2])])[0]
    assert row["score"] == score and len(row["metrics"]["rollouts"]) == 4


@pytest.mark.parametrize("argv, message", [
    (["--resume"], "--resume needs --out (the results file to continue)"),
    (["--push", "2:40"], "argument --push: must be 3 finite numbers separated by ':', got '2:40'"),
    (["--turn", "2:90:5"], "argument --turn: must be 2 or more finite numbers separated by ':' (an even count)"),
    (["--workers", "-1"], "argument --workers: must be an integer"),
])
def test_tune_usage_errors_exit_2_naming_the_option(argv, message, capsys):
    assert cli.main(["tune", "--evals", "2", *argv]) == 2
    assert message in capsys.readouterr().err


def test_unreachable_cluster_address_is_named_and_exits_2(capsys):
    assert cli.main(["tune", "--evals", "2", "--address", "127.0.0.1:1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--address 127.0.0.1:1: no Ray head answers at 127.0.0.1:1" in err


def test_all_gaits_tuner_runs_on_the_tuning_engine_and_resumes(tmp_path, capsys):
    from synergait.controllers import walker_tuning

    out = tmp_path / "all.json"
    argv = ["--evals", "3", "--popsize", "2", "--seconds", "0.3", "--styles", "walk", "--speeds", "--push", "0",
            "--params", "lean", "torso_kp_pitch", "--no-progress", "--out", str(out)]
    assert walker_tuning.main(argv) == 0
    doc = json.loads(out.read_text())
    assert doc["command"] == ".venv/bin/python -m synergait.controllers.walker_tuning " + " ".join(argv)
    assert doc["tuned"] == ["lean", "torso_kp_pitch"] and doc["optimiser"].startswith("pycma ")
    assert [r["style"] for r in doc["rollouts"]] == ["walk"] and doc["rollouts"][0]["seconds"] == 0.3
    rows = [json.loads(line) for line in Path(doc["results"]).read_text().splitlines()]
    assert [r["eval"] for r in rows] == [0, 1, 2]
    assert doc["score"] == max(r["score"] for r in rows)
    objective = walker_tuning.AllGaitsObjective(load_gains().to_dict(), walker_tuning.AllGaitsSettings(
        styles=("walk",), seconds=0.3, speeds=(), push=0.0))
    assert objective(rows[0]["params"]).score == rows[0]["score"]  # eval 0: the start point, scored alike
    assert load_gains(out) == objective.gains(rows[doc["eval"]]["params"])
    capsys.readouterr()
    assert walker_tuning.main(argv + ["--resume"]) == 0  # all three read back: the same best
    assert json.loads(out.read_text())["gains"] == doc["gains"]


def test_every_tuning_bound_lies_inside_the_gains_file_schema():
    """A tuned candidate must load as a gains file: the search space's bounds are within the schema's
    (a run once proposed step_width -0.0017, which the schema refuses)."""
    from synergait.controllers import balance

    props = balance.gains_schema()["properties"]["gains"]["properties"]
    for name, (lo, hi) in tuning.SPACE.items():
        bounds = props[name]
        assert lo >= bounds.get("minimum", -np.inf) and hi <= bounds.get("maximum", np.inf), name
        assert "enum" not in bounds or {lo, hi} <= set(bounds["enum"]), name


def test_all_gaits_style_score_pays_for_the_crab():
    """A style rollout's score is lower by crab_weight x |crab| [rad], the crab recorded in its row."""
    from synergait.controllers.walker_tuning import AllGaitsObjective, AllGaitsSettings

    start = load_gains().to_dict()
    out = {}
    for wt in (0.0, 2.0):
        obj = AllGaitsObjective(start, AllGaitsSettings(styles=("walk",), seconds=4.0, speeds=(), push=0.0,
                                                        crab_weight=wt))
        out[wt] = obj.run_part({}, {"style": "walk"})
    row = out[0.0].metrics["rollouts"][0]
    assert row["crab_deg"] is not None and abs(row["crab_deg"]) > 1.0  # the shipped walk crabs
    assert out[0.0].score - out[2.0].score == pytest.approx(2.0 * abs(np.radians(row["crab_deg"])), abs=0.01)


@pytest.mark.parametrize("weight", ["-1", "nan"])
def test_walker_tuning_refuses_a_bad_crab_weight(weight, capsys, tmp_path):
    from synergait.controllers import walker_tuning

    with pytest.raises(SystemExit) as e:
        walker_tuning.main(["--crab-weight", weight, "--out", str(tmp_path / "w.json")])
    assert e.value.code == 2 and "--crab-weight" in capsys.readouterr().err


def test_walker_tuner_refuses_an_unknown_gain_before_any_evaluation(capsys, tmp_path):
    from synergait.controllers import walker_tuning

    with pytest.raises(SystemExit) as e:
        walker_tuning.main(["--evals", "1", "--params", "bogus", "--out", str(tmp_path / "w.json")])
    assert e.value.code == 2 and "invalid choice: 'bogus'" in capsys.readouterr().err
    assert not (tmp_path / "w.json.jsonl").exists()
