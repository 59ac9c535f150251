"""The sweep engine: strict JSON rows, the results file (refuse, resume, torn lines), skipping what is
recorded, and a local Ray instance giving the rows the single-process path gives."""

import json
import sys

import numpy as np
import pytest

from synergait.controllers import sweeps
from synergait.controllers.sweeps import LocalBackend, Outcome, ResultsFile, ResultsFileError, Sweep, Task

CALLS = []


def noisy_sum(params, seed):
    """A cheap seeded task: the mean of seeded draws scaled by params['a']; NaN for a = -1."""
    CALLS.append(params["a"])
    if params["a"] == -1:
        return Outcome(float("nan"), {"draws": [float("inf")]})
    x = np.random.default_rng(seed).standard_normal(1000) * params["a"]
    return Outcome(float(x.mean()), {"n": np.int64(x.size), "max": np.float32(x.max()), "pair": (1, 2.5)})


def tasks(n=6):
    return [Task(i, {"a": float(i + 1)}, 10 + i) for i in range(n)]


def strict_loads(line):
    def bad(c):
        raise ValueError(f"non-strict JSON constant {c}")
    return json.loads(line, parse_constant=bad)


def test_rows_are_strict_json_without_nan(tmp_path):
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as res, Sweep(noisy_sum, LocalBackend(), res, progress=False) as sw:
        rows = sw.run([Task("nan", {"a": -1.0}, 0), Task("ok", {"a": 2.0}, 3)])
    lines = path.read_text().splitlines()
    assert len(lines) == 2
    first, second = (strict_loads(s) for s in lines)
    assert first["score"] is None and first["metrics"] == {"draws": [None]}
    assert second["metrics"]["n"] == 1000 and second["metrics"]["pair"] == [1, 2.5]
    assert second["score"] == rows["ok"]["score"] == pytest.approx(
        float((np.random.default_rng(3).standard_normal(1000) * 2.0).mean()), abs=0)
    assert set(second) >= {"eval", "params", "seed", "score", "metrics", "config", "wall_s", "cpu_s", "worker"}


def test_existing_file_needs_resume_and_resume_skips_recorded(tmp_path):
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as res, Sweep(noisy_sum, LocalBackend(), res, progress=False) as sw:
        sw.run(tasks(3))
    with pytest.raises(ResultsFileError, match=r"r\.jsonl: already holds evaluations; pass --resume"):
        ResultsFile(path)
    CALLS.clear()
    with ResultsFile(path, resume=True) as res, Sweep(noisy_sum, LocalBackend(), res, progress=False) as sw:
        rows = sw.run(tasks(6))
        assert (sw.resumed, sw.evaluated) == (3, 3)
    assert CALLS == [4.0, 5.0, 6.0]  # only the missing evaluations ran
    ids = [json.loads(s)["eval"] for s in path.read_text().splitlines()]
    assert ids == [0, 1, 2, 3, 4, 5]
    with ResultsFile(tmp_path / "fresh.jsonl") as res, Sweep(noisy_sum, LocalBackend(), res, progress=False) as sw:
        fresh = sw.run(tasks(6))
    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_s", "cpu_s", "worker")}  # noqa: E731
    assert [strip(r) for r in rows.values()] == [strip(r) for r in fresh.values()]


def test_interrupted_sweep_keeps_finished_rows_and_torn_line_is_redone(tmp_path):
    path = tmp_path / "r.jsonl"

    def dies_at_3(params, seed):
        if params["a"] == 4.0:
            raise KeyboardInterrupt
        return noisy_sum(params, seed)

    with ResultsFile(path) as res, Sweep(dies_at_3, LocalBackend(), res, config="noisy", progress=False) as sw:
        with pytest.raises(KeyboardInterrupt):
            sw.run(tasks(6))
    assert len(path.read_text().splitlines()) == 3
    with open(path, "a") as fh:  # a kill in the middle of a write leaves a torn last line
        fh.write('{"eval": 3, "params": {"a"')
    with ResultsFile(path, resume=True) as res:
        assert sorted(res.rows) == [0, 1, 2]
        with Sweep(noisy_sum, LocalBackend(), res, config="noisy", progress=False) as sw:
            sw.run(tasks(6))
            assert (sw.resumed, sw.evaluated) == (3, 3)
    rows = [strict_loads(s) for s in path.read_text().splitlines()]
    assert [r["eval"] for r in rows] == [0, 1, 2, 3, 4, 5]


def test_resume_refuses_rows_of_another_sweep(tmp_path):
    path = tmp_path / "r.jsonl"
    with ResultsFile(path) as res, Sweep(noisy_sum, LocalBackend(), res, config={"k": 1}, progress=False) as sw:
        sw.run(tasks(2))
    with ResultsFile(path, resume=True) as res, Sweep(noisy_sum, LocalBackend(), res, config={"k": 2},
                                                      progress=False) as sw:
        with pytest.raises(ResultsFileError, match=r"r\.jsonl line 1 \(eval 0\): written by another sweep"):
            sw.run(tasks(2))
    other = [Task(0, {"a": 1.0}, 99), Task(1, {"a": 2.0}, 11)]
    with ResultsFile(path, resume=True) as res, Sweep(noisy_sum, LocalBackend(), res, config={"k": 1},
                                                      progress=False) as sw:
        with pytest.raises(ResultsFileError, match=r"line 1 \(eval 0\): recorded seed 10 differs from this run's 99"):
            sw.run(other)


def test_bad_line_and_duplicate_ids_are_named(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text('{"eval": 0}\nnot json\n')
    with pytest.raises(ResultsFileError, match=r"r\.jsonl line 2: not a JSON row"):
        ResultsFile(path, resume=True)
    path.write_text('{"eval": 0}\n{"eval": 0}\n')
    with pytest.raises(ResultsFileError, match=r"line 2: eval 0 is already on line 1"):
        ResultsFile(path, resume=True)


def test_negative_workers_is_refused():
    with pytest.raises(sweeps.BackendError, match="--workers -1"):
        sweeps.make_backend(-1)


@pytest.fixture(scope="module")
def ray_backend():
    ray = pytest.importorskip("ray")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers cannot import this test file
    backend = sweeps.RayBackend(workers=2)
    yield backend
    backend.close()
    assert not ray.is_initialized()


def test_local_ray_gives_the_single_process_rows_streamed_as_they_finish(ray_backend, tmp_path):
    assert (ray_backend.name, ray_backend.workers) == ("ray", 2)
    with Sweep(noisy_sum, LocalBackend(), progress=False) as sw:
        local = sw.run(tasks(8))
    with ResultsFile(tmp_path / "r.jsonl") as res, Sweep(noisy_sum, ray_backend, res, progress=False) as sw:
        remote = sw.run(tasks(8))
    assert list(remote) == list(range(8))  # returned in task order
    for i in range(8):
        assert remote[i]["score"] == local[i]["score"] and remote[i]["metrics"] == local[i]["metrics"]
    written = [json.loads(s)["eval"] for s in (tmp_path / "r.jsonl").read_text().splitlines()]
    assert sorted(written) == list(range(8))


def test_ray_task_error_reaches_the_driver(ray_backend):
    def fails(params, seed):
        raise ValueError(f"servo {params['id']} out of range")

    with Sweep(fails, ray_backend, config="fails", progress=False) as sw:
        with pytest.raises(ValueError, match="servo 7 out of range"):
            sw.run([Task(0, {"id": 7}, 0)])
