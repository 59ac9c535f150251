"""The sweeps on the engine: push bisection (one task per direction), convergence (graphs x sizes x
seeds) and crowd start seeds give the same figures on a local Ray instance as in one process, and
resume from their results files without running anything twice."""

import json

import numpy as np
import pytest

from synergait import cli


@pytest.fixture(scope="module")
def ray_up():
    pytest.importorskip("ray")
    from synergait.controllers import sweeps

    backend = sweeps.RayBackend(workers=2)  # the benches below join this instance
    yield backend
    backend.close()


def bench(capsys, *argv):
    assert cli.main(["bench", *argv, "--no-progress", "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def rows(path):
    return {r["eval"]: {k: (v if k != "metrics" else {a: b for a, b in v.items() if a != "timing"}) for k, v in r.items()
                        if k not in ("wall_s", "cpu_s", "worker")}
            for r in map(json.loads, path.read_text().splitlines())}


PUSH = ["push", "--before", "1.5", "--after", "0.5", "--iterations", "2", "--max-impulse", "60",
        "--directions", "forward", "left"]


def test_push_directions_on_ray_equal_one_process_and_resume(ray_up, capsys, tmp_path):
    local = bench(capsys, *PUSH, "--workers", "0", "--out", str(tmp_path / "l.jsonl"))
    remote = bench(capsys, *PUSH, "--workers", "2", "--out", str(tmp_path / "r.jsonl"))
    assert (local["sweep"]["backend"], remote["sweep"]["backend"]) == ("local", "ray")
    assert remote["max_impulse_Ns"] == local["max_impulse_Ns"] and remote["walks_unpushed"] is True
    assert rows(tmp_path / "r.jsonl") == rows(tmp_path / "l.jsonl")
    for name in ("forward", "left"):
        probes = rows(tmp_path / "l.jsonl")[name]["metrics"]["probes"]
        best = local["max_impulse_Ns"][name]
        assert probes[0][0] == 60.0 and (best == 60.0) == probes[0][1]
        if best < 60.0:  # bisection over [0, 60]: two halvings
            assert [p[0] for p in probes[1:]] == [30.0, 15.0 if not probes[1][1] else 45.0]
            assert best == max([0.0] + [p[0] for p in probes[1:] if p[1]])
    again = bench(capsys, *PUSH, "--workers", "2", "--out", str(tmp_path / "r.jsonl"), "--resume")
    assert (again["sweep"]["evaluated"], again["sweep"]["resumed"]) == (0, 3)
    assert again["max_impulse_Ns"] == local["max_impulse_Ns"]


CONV = ["convergence", "--graphs", "all-to-all,chain", "--n-min", "3", "--n-max", "4", "--k-factors", "1.5,3",
        "--runs", "8", "--t-end", "12", "--seeds", "0", "1", "--no-plot"]


def test_convergence_tasks_on_ray_equal_one_process_and_average_the_seeds(ray_up, capsys, tmp_path):
    from synergait.benchmarks import convergence

    local = bench(capsys, *CONV, "--workers", "0", "--out-dir", str(tmp_path / "l"))
    remote = bench(capsys, *CONV, "--workers", "2", "--out-dir", str(tmp_path / "r"), "--out", str(tmp_path / "r.jsonl"))
    assert remote["sweep"]["evaluated"] == 2 * 2 * 2  # graphs x sizes x seeds
    assert remote["cases"] == local["cases"] and remote["slopes"] == local["slopes"]
    one = [convergence.measure(("chain",), (4,), (1.5, 3.0), runs=8, seed=s, t_end=12.0)["cases"] for s in (0, 1)]
    got = [c for c in local["cases"] if c["graph"] == "chain" and c["N"] == 4]
    for i, case in enumerate(got):
        assert case["rate"] == pytest.approx(np.mean([one[0][i]["rate"], one[1][i]["rate"]]), rel=1e-12)
    assert set(rows(tmp_path / "r.jsonl")) == {f"{g}/{n}/{s}" for g in ("all-to-all", "chain") for n in (3, 4)
                                               for s in (0, 1)}


def test_crowd_seeds_on_ray_equal_one_process(ray_up, capsys, tmp_path):
    argv = ["crowd_seeds", "--scenario", "lockstep", "--seeds", "0", "1", "--seconds", "0.5"]
    local = bench(capsys, *argv, "--workers", "0", "--out", str(tmp_path / "l.jsonl"))
    remote = bench(capsys, *argv, "--workers", "2", "--out", str(tmp_path / "r.jsonl"))
    assert rows(tmp_path / "r.jsonl") == rows(tmp_path / "l.jsonl")
    assert local["characters"] == 9 and local["seeds"] == [0, 1]
    assert remote["standing_fraction_mean"] == local["standing_fraction_mean"]
    r = rows(tmp_path / "l.jsonl")
    assert r[0]["metrics"]["fell"] != [] and r[0]["seed"] == 0 and r[1]["seed"] == 1
    assert r[0]["metrics"]["order_parameter_initial"] != r[1]["metrics"]["order_parameter_initial"]  # seeds differ
    fallen = sum(v["fallen"] for v in local["per_seed"].values())
    assert sum(local["fall_causes"].values()) == fallen  # every fall has one cause
    assert all(sum(v["fall_causes"].values()) == v["fallen"] for v in local["per_seed"].values())
