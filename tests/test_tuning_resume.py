"""`synergait tune` on a local Ray instance, interrupted with SIGINT part-way and rerun with --resume:
the file ends with every evaluation once, equal to an uninterrupted single-process run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from synergait.controllers import balance, tuning

NAMES = ["torso_kp_pitch", "lean", "vf_kv_sag", "swing_knee_lift", "ip_sag"]


def strip(row):
    return {k: v for k, v in row.items() if k not in ("wall_s", "cpu_s", "worker")}


def _rows(path):
    return [json.loads(s) for s in Path(path).read_text().splitlines()]


@pytest.mark.integration
def test_sigint_then_resume_ends_with_every_evaluation_once(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "t.jsonl"
    # the start point and four generations of 3; candidates near the shipped gains that walk their 6 s, so that
    # the run is still going when the signal comes (with sigma 0.3 and 2 s, candidates that fell at once let the
    # whole run finish within a few ms of the second row)
    n = 13
    local = tuning.tune(tuning.Objective(balance.load_gains().to_dict(), tuning.RolloutSettings(seconds=6.0)), NAMES,
                        evals=n, seed=3, sigma0=0.1, popsize=3, progress=False)
    cmd = [sys.executable, "-m", "synergait.cli", "tune", "--evals", str(n), "--popsize", "3", "--rng", "3",
           "--sigma", "0.1", "--params", *NAMES, "--seconds", "6.0", "--workers", "2", "--out", str(out),
           "--no-progress", "--json"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # the child gets SIGINT's default action whatever this process inherited: a suite started in the background
    # (`cmd &`, nohup) ignores SIGINT, the child inherited that, ignored the signal and finished with exit 0
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_file() and len(out.read_text().splitlines()) >= 2:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # 130 from our KeyboardInterrupt handler; now and then Ray's core worker dies on the signal first and the
    # driver exits 1 (seen once in CI on a quiet machine). The contract is the file: whole lines, resumable.
    assert proc.returncode in (130, 1), err.decode()[-2000:]
    text = out.read_text()
    assert text.endswith("\n")  # SIGINT waits for a whole line
    before = _rows(out)
    assert 2 <= len(before) < n, f"{len(before)} rows when interrupted"
    done = subprocess.run(cmd + ["--resume"], capture_output=True, env=env, cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    summary = json.loads(done.stdout)
    assert (summary["backend"], summary["resumed"], summary["evaluated"]) == ("ray", len(before), n - len(before))
    rows = _rows(out)
    assert len(rows) == n and sorted(r["eval"] for r in rows) == list(range(n))
    by_id = {r["eval"]: strip(r) for r in rows}
    assert [by_id[i] for i in range(n)] == [strip(r) for r in local.rows]  # = the uninterrupted run
