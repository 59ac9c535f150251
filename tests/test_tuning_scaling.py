"""`synergait bench tune_scaling`: the same seeded evaluations on Ray with 1 and 2 workers (its keys and the
equality of the two runs; the speedup itself is a benchmark figure, not asserted here)."""

import json
import os

import pytest

from synergait import cli


def test_tune_scaling_bench_runs_the_same_evaluations_on_1_and_2_workers(capsys):
    pytest.importorskip("ray")
    assert cli.main(["bench", "tune_scaling", "--evals", "4", "--popsize", "3", "--seconds", "0.5",
                     "--no-progress", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["backend"] == "ray" and set(r["wall_s"]) == {"1", "2"} and r["same_results"] is True
    assert r["speedup"] == pytest.approx(r["wall_s"]["1"] / r["wall_s"]["2"], abs=1e-3)
    assert (r["evals"], r["rollout_s"], r["cpus"]) == (4, 0.5, os.cpu_count())
