"""Rollout sweeps on Ray: one evaluation per task, streamed back and persisted as each one finishes.

A sweep is a list of :class:`Task` (an ``eval`` id, its parameters and seed) and one picklable task
function ``fn(params, seed) -> Outcome`` (a frozen dataclass or a module-level function). A task
function that also has ``parts(params) -> [part, ...]``, ``run_part(params, part) -> Outcome`` and
``combine([Outcome, ...]) -> Outcome`` (one part per rollout, say) is run one backend task per part,
and the evaluation's row is written once all its parts are in. A backend runs the tasks and yields
each result as soon as it is done:

* :class:`RayBackend` -- one Ray task per evaluation (``num_cpus=1``), on a Ray instance started on
  this machine (``num_cpus=workers``, no dashboard, a small object store) or on a running cluster
  (``address``); results come back in completion order through ``ray.wait``.
* :class:`LocalBackend` -- the same task function called in this process, in task order: the
  reference path for tests and equality checks (``--workers 0``).

:class:`Sweep` writes one strict-JSON line per finished evaluation to a :class:`ResultsFile`
(``eval``, ``params``, ``seed``, ``score``, ``metrics``, ``config``, ``wall_s``, ``cpu_s``, ``worker``; flushed
and fsynced line by line, non-finite numbers written as ``null``), shows progress on stderr
(tqdm), and on ``--resume`` skips every evaluation the file already holds: a killed sweep loses
nothing and repeats nothing. A resumed row must match its task (same parameters, seed and sweep
configuration), else :class:`ResultsFileError` names the file, line and ``eval`` at fault.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, NamedTuple

import numpy as np

from synergait.output import jsonable as _jsonable

from .errors import ControllerError


class SweepError(ControllerError, RuntimeError):
    """A sweep could not run (backend, results file)."""


class ResultsFileError(SweepError):
    """A results file cannot be written or resumed (exists without --resume, bad line, other configuration)."""


class BackendError(SweepError):
    """The distributed backend could not start or join its cluster."""


class Task(NamedTuple):
    """One evaluation: ``eval`` id (int or str, unique in its sweep), JSON-ready ``params`` and ``seed``;
    ``extra`` (driver side only, not sent to the worker) is copied into the result row."""

    eval: int | str
    params: dict
    seed: Any = None
    extra: dict | None = None


class Outcome(NamedTuple):
    """What a task function returns: ``score`` (float or None) and JSON-ready ``metrics``."""

    score: float | None
    metrics: dict


def jsonable(obj):
    """A strict-JSON copy of a sweep row (:func:`synergait.output.jsonable` with ``strict``: a type
    that is not JSON-ready is a TypeError, so rows replay exactly)."""
    return _jsonable(obj, strict=True)


def dumps(obj) -> str:
    """One strict-JSON line (no NaN, no inf)."""
    return json.dumps(jsonable(obj), allow_nan=False, separators=(",", ":"))


def config_id(config) -> str:
    """A short, stable hash of a JSON-ready sweep configuration (stored in every row)."""
    return hashlib.sha1(dumps(config).encode()).hexdigest()[:12]


class ResultsFile:
    """Append-only JSON-lines file of evaluations, one row per line, keyed by ``eval``.

    path: the ``.jsonl`` file; resume: load the rows it already holds (a torn last line, left by a
    kill mid-write, is cut off and its evaluation runs again); without ``resume`` an existing
    non-empty file is refused (:class:`ResultsFileError`) rather than mixed into."""

    def __init__(self, path, resume: bool = False):
        self.path = Path(path)
        self.rows: dict = {}
        self.lines: dict = {}  # eval -> line number, for error messages
        if self.path.is_file() and self.path.stat().st_size > 0:
            if not resume:
                raise ResultsFileError(f"{self.path}: already holds evaluations; pass --resume to continue it "
                                       f"or choose another --out")
            self._load()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a", encoding="utf-8")

    def _load(self) -> None:
        data = self.path.read_bytes()
        keep = data.rfind(b"\n") + 1  # everything after the last newline is a torn write
        for n, line in enumerate(data[:keep].decode("utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ResultsFileError(f"{self.path} line {n}: not a JSON row ({exc.msg})") from None
            if not isinstance(row, dict) or "eval" not in row:
                raise ResultsFileError(f"{self.path} line {n}: a row needs an 'eval' id")
            if row["eval"] in self.rows:
                raise ResultsFileError(f"{self.path} line {n}: eval {row['eval']!r} is already on line "
                                       f"{self.lines[row['eval']]}")
            self.rows[row["eval"]] = row
            self.lines[row["eval"]] = n
        if keep < len(data):
            with open(self.path, "r+b") as fh:
                fh.truncate(keep)

    def append(self, row: dict) -> None:
        """Write one row as a strict-JSON line, flushed and fsynced before returning; SIGINT and
        SIGTERM wait until the line is whole (a kill -9 can still tear it: the next resume cuts it)."""
        line = dumps(row) + "\n"
        hold = {signal.SIGINT, signal.SIGTERM} if hasattr(signal, "pthread_sigmask") else set()
        old = signal.pthread_sigmask(signal.SIG_BLOCK, hold) if hold else None
        try:
            self._fh.write(line)
            self._fh.flush()
            os.fsync(self._fh.fileno())
        finally:
            if hold:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
        self.rows[row["eval"]] = row
        self.lines[row["eval"]] = len(self.lines) + 1

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _call(fn, params, seed) -> dict:
    """Run one evaluation (in a worker or in this process); score, metrics, wall time and where it ran."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(params, seed)
    score, metrics = (out.score, out.metrics) if isinstance(out, Outcome) else out
    return {"score": score, "metrics": metrics, "wall_s": round(time.perf_counter() - t0, 4),
            "cpu_s": round(time.process_time() - c0, 4), "worker": f"{socket.gethostname()}:{os.getpid()}"}


class LocalBackend:
    """Every evaluation in this process, in task order (the single-process reference path)."""

    name = "local"

    def __init__(self):
        self.workers = 0
        self.address = None

    def imap_unordered(self, fn: Callable, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict]]:
        for task in tasks:
            yield task, _call(fn, task.params, task.seed)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RayBackend:
    """One Ray task per task (an evaluation, or one rollout of it), results yielded as they finish (``ray.wait``).

    workers: CPUs of the Ray instance started here (``ray.init(num_cpus=workers)``; default: this
    machine's CPUs) or, with ``address``, the most tasks kept in flight (default: the cluster's CPUs);
    address: a running cluster (``"auto"`` or ``"HOST:6379"``) to join instead of starting one;
    object_store_mb: object store of a Ray started here (tasks move only parameters and metrics);
    log_to_driver: forward the workers' stdout/stderr here (off: the progress bar stays readable; a
    failing task still raises its exception here). Without ``address`` a new instance always starts
    (``address="local"``: a cluster that ``ray start`` left running here is not joined by accident).
    A Ray already initialised in this process is reused and left running by :meth:`close`."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None, object_store_mb: int = 128,
                 log_to_driver: bool = False):
        try:
            import ray
        except ImportError as exc:  # pragma: no cover - ray is a dependency
            raise BackendError(f"the ray backend needs the 'ray' package ({exc}); or run with --workers 0") from None
        self._ray = ray
        self.address = address
        self._owner = False
        if not ray.is_initialized():
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report from a headless sweep
            opts = dict(include_dashboard=False, log_to_driver=log_to_driver, logging_level="WARNING",
                        configure_logging=True)
            if address:
                _check_reachable(address)
            try:
                if address:
                    ray.init(address=address, **opts)
                else:
                    ray.init(address="local", num_cpus=int(workers or os.cpu_count() or 1),
                             object_store_memory=int(object_store_mb) * 2 ** 20, **opts)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = f"the cluster at --address {address}" if address else "a local Ray instance"
                raise BackendError(f"could not start or join {where}: {exc}") from None
            self._owner = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = int(workers) if workers else cpus
        self._remote = ray.remote(num_cpus=1, max_retries=2)(_call)

    def imap_unordered(self, fn: Callable, tasks: Iterable[Task]) -> Iterator[tuple[Task, dict]]:
        """Submit tasks (at most ``4 x workers`` in flight) and yield ``(task, result)`` as each finishes."""
        ray = self._ray
        fn_ref = ray.put(fn)
        todo = iter(tasks)
        pending: dict = {}
        window = max(4 * self.workers, 1)
        try:
            while True:
                for task in todo:
                    pending[self._remote.remote(fn_ref, task.params, task.seed)] = task
                    if len(pending) >= window:
                        break
                if not pending:
                    return
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    yield pending.pop(ref), ray.get(ref)
        finally:
            for ref in pending:  # interrupted or abandoned: do not leave work running
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._owner and self._ray.is_initialized():
            self._ray.shutdown()
            self._owner = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """BackendError unless something accepts TCP connections at a ``HOST:PORT`` address (Ray itself
    retries an unreachable head for minutes); ``auto`` and other forms are left to Ray."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise BackendError(f"--address {address}: no Ray head answers at {host}:{port} ({exc.strerror or exc}); "
                           f"start one there with 'ray start --head --port {port}'") from None


def make_backend(workers: int | None = None, address: str | None = None):
    """``LocalBackend`` for ``workers == 0`` (and no address), else a :class:`RayBackend`."""
    if workers == 0 and not address:
        return LocalBackend()
    if workers is not None and workers < 0:
        raise BackendError(f"--workers {workers}: give 0 (this process) or a positive number of Ray workers")
    return RayBackend(workers=workers, address=address)


class Sweep:
    """Runs tasks on a backend, writes each result row as it arrives and skips rows already recorded.

    fn: task function ``fn(params, seed) -> Outcome | (score, metrics)``; backend: :class:`RayBackend`
    or :class:`LocalBackend`; results: :class:`ResultsFile` or None (rows kept in memory only);
    config: JSON-ready description of everything besides params and seed that fixes a result
    (its hash is stored in every row and checked on resume); total: evaluations expected (progress
    bar); progress: tqdm bar on stderr."""

    def __init__(self, fn: Callable, backend, results: ResultsFile | None = None, config=None,
                 total: int | None = None, progress: bool = True, desc: str = "sweep"):
        from tqdm import tqdm

        self.fn = fn
        self.backend = backend
        self.results = results
        if config is None:
            config = fn if dataclasses.is_dataclass(fn) else f"{fn.__module__}.{fn.__qualname__}"
        self.config = config_id(config)
        self.rows: dict = dict(results.rows) if results else {}
        self.resumed = 0
        self.evaluated = 0
        self._best = None  # highest score so far (progress bar)
        self._bar = tqdm(total=total, desc=desc, unit="eval", file=sys.stderr, disable=not progress,
                         dynamic_ncols=True, leave=True)

    def _check(self, task: Task, row: dict) -> None:
        where = self.results.path if self.results else "results"
        line = self.results.lines.get(task.eval, "?") if self.results else "?"
        if row.get("config") != self.config:
            raise ResultsFileError(f"{where} line {line} (eval {task.eval!r}): written by another sweep "
                                   f"configuration (config {row.get('config')} here {self.config}); resume it "
                                   f"with the options that wrote it, or choose another --out")
        for key, want in (("params", task.params), ("seed", task.seed)) + tuple((task.extra or {}).items()):
            if row.get(key) != jsonable(want):
                raise ResultsFileError(f"{where} line {line} (eval {task.eval!r}): recorded {key} "
                                       f"{row.get(key)!r} differs from this run's {jsonable(want)!r}")

    def run(self, tasks: list[Task]) -> dict:
        """Rows of ``tasks`` (``{eval: row}`` in task order): recorded ones checked and reused, the
        others evaluated on the backend and appended to the file as each finishes."""
        todo = []
        for task in tasks:
            if task.eval in self.rows:
                self._check(task, self.rows[task.eval])
                self.resumed += 1
                self._bar.update(1)
            else:
                todo.append(task)
        if not hasattr(self.fn, "parts"):
            for task, res in self.backend.imap_unordered(self.fn, todo):
                self._finish(task, res)
        else:  # one backend task per part (rollout) of an evaluation; its row once all parts are in
            by_id = {t.eval: t for t in todo}
            subtasks = [Task((t.eval, j), t.params, part) for t in todo for j, part in enumerate(self.fn.parts(t.params))]
            need = {t.eval: 0 for t in todo}
            for sub in subtasks:
                need[sub.eval[0]] += 1
            got: dict = {}
            for sub, res in self.backend.imap_unordered(_Part(self.fn), subtasks):
                eid, j = sub.eval
                got.setdefault(eid, {})[j] = res
                if len(got[eid]) == need[eid]:
                    done = got.pop(eid)
                    parts = [done[k] for k in range(need[eid])]
                    out = self.fn.combine([Outcome(r["score"], r["metrics"]) for r in parts])
                    self._finish(by_id[eid], {"score": out.score, "metrics": out.metrics,
                                              "wall_s": round(sum(r["wall_s"] for r in parts), 4),
                                              "cpu_s": round(sum(r["cpu_s"] for r in parts), 4),
                                              "worker": ",".join(sorted({r["worker"] for r in parts}))})
        return {t.eval: self.rows[t.eval] for t in tasks}

    def _finish(self, task: Task, res: dict) -> None:
        row = jsonable({"eval": task.eval, "params": task.params, "seed": task.seed, **(task.extra or {}),
                        "score": res["score"], "metrics": res["metrics"], "config": self.config,
                        "wall_s": res["wall_s"], "cpu_s": res["cpu_s"], "worker": res["worker"]})
        if self.results is not None:
            self.results.append(row)
        self.rows[task.eval] = row
        self.evaluated += 1
        self._bar.update(1)
        if row["score"] is not None:
            self._best = row["score"] if self._best is None else max(self._best, row["score"])
            self._bar.set_postfix_str(f"best {self._best:.3f}", refresh=False)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclasses.dataclass(frozen=True)
class _Part:
    """Backend task function for one part of an evaluation: ``fn.run_part(params, part)``."""

    fn: Any

    def __call__(self, params, part):
        return self.fn.run_part(params, part)


def address(text: str) -> str:
    """Argument type of --address: ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT`` (returned as given)."""
    import argparse

    hostport = text.strip().split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if text.strip() != "auto" and not (host and port.isdigit() and 0 < int(port) < 65536):
        raise argparse.ArgumentTypeError(f"must be 'auto' or HOST:PORT of a Ray head (HOST:6379), got {text!r}")
    return text.strip()


def add_arguments(parser, workers_default: int | None = None, out_help: str = "JSON-lines file of the evaluations") -> None:
    """The engine options every sweep command shares: --workers, --address, --out, --resume, --no-progress."""
    from synergait import cli_types as ct

    parser.add_argument("--workers", type=ct.integer(0, 100000), default=workers_default,
                        help="Ray workers (0: every evaluation in this process, no Ray; default: "
                             + ("this machine's CPUs" if workers_default is None else "%(default)s") + ")")
    parser.add_argument("--address", type=address, default=None, metavar="HOST:PORT",
                        help="join a running Ray cluster ('auto' or the head's HOST:6379) instead of starting one here")
    parser.add_argument("--out", type=ct.output_file(), default=None, metavar="FILE.jsonl",
                        help=out_help + " (one line per evaluation, written as each finishes)")
    parser.add_argument("--resume", action="store_true", help="continue the --out file: skip the evaluations it holds")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def check_arguments(args) -> None:
    """UsageError for --resume without --out (for a command's ``check``)."""
    from synergait import cli_types as ct

    ct.requires(args, "resume", "out", "the results file to continue")


def open_results(args) -> ResultsFile | None:
    """The --out results file (resumed with --resume), or None without --out."""
    if getattr(args, "resume", False) and not getattr(args, "out", None):
        raise ResultsFileError("--resume needs --out FILE.jsonl (the file to continue)")
    return ResultsFile(args.out, resume=args.resume) if getattr(args, "out", None) else None


def run_tasks(fn: Callable, tasks: list[Task], args, desc: str = "sweep", config=None) -> tuple[dict, dict]:
    """Run ``tasks`` with the backend and results file the engine options in ``args`` name.

    Returns ``(rows, info)``: rows ``{eval: row}`` in task order, info the JSON-ready ``backend``,
    ``workers``, ``evaluated``, ``resumed`` and ``out``."""
    results = open_results(args)
    try:
        with make_backend(args.workers, args.address) as backend, \
                Sweep(fn, backend, results, config=config, total=len(tasks), progress=not args.no_progress,
                      desc=desc) as sweep:
            rows = sweep.run(tasks)
            info = {"backend": backend.name, "workers": backend.workers, "address": backend.address,
                    "evaluated": sweep.evaluated, "resumed": sweep.resumed, "out": args.out}
    finally:
        if results is not None:
            results.close()
    return rows, info
