"""Checks of a scenario file beyond its schema's types: how the file is read (UTF-8 TOML, not a
binary file), every number finite, gains that must not be negative, a time step and duration that
give a run, character counts that fit in memory.

:func:`read_scenario_file` and :func:`check_values` raise :class:`ScenarioError` naming the file and
the key; the schema in :mod:`synergait.controllers.scenarios` calls them (``load_scenario`` and
``validate``), and so may any other scenario loader.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from .errors import ScenarioError

#: Largest control / integration step of a scenario [s] (10 Hz); a step beyond it is no gait.
MAX_DT = 0.1
#: A run must have at least this many steps (``seconds >= MIN_STEPS * dt``).
MIN_STEPS = 10
#: Longest scenario run [s] (one day).
MAX_SECONDS = 86400.0
#: Largest value of any character-count key (``followers``, ``couples``, ...).
MAX_COUNT = 1000

#: Keys (``section.key``) that must be >= 0: coupling gains (a negative gain repels the
#: oscillators and the order parameter of the run is undefined).
NONNEGATIVE = ("coupling.k", "coupling.alpha", "music.group_k")
#: Integer keys that count characters or trials.
COUNTS = ("crowd.followers", "crowd.per_row", "groups.per_group", "groups.per_row", "rank.soldiers",
          "dance.couples", "models.trials", "models.sources", "models.pca_components", "model.n_periodic")


def read_scenario_file(path: str | Path) -> dict:
    """The TOML table of ``path``; ScenarioError for an unreadable, binary, non-UTF-8 or non-TOML file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc.strerror})") from None
    if b"\x00" in data:
        raise ScenarioError(f"{path}: a binary file, not a scenario TOML file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r}); "
                            f"a scenario is a TOML text file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def _walk(obj: Any, key: str):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _walk(v, f"{key}.{k}" if key else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk(v, f"{key}[{i}]")
    else:
        yield key, obj


def _get(cfg: dict, dotted: str):
    section, _, key = dotted.rpartition(".")
    table = cfg.get(section, {}) if section else cfg
    return table.get(key) if isinstance(table, dict) else None


def check_values(cfg: dict, where: str) -> None:
    """Raise ScenarioError (naming ``where`` and the key) for a non-finite number, a negative gain,
    a time step outside (0, MAX_DT], a run shorter than MIN_STEPS steps or a count above MAX_COUNT.
    ``cfg``: the parsed table (top-level keys at top level, sections as nested dicts)."""
    for key, v in _walk(cfg, ""):
        if isinstance(v, float) and not math.isfinite(v):
            raise ScenarioError(f"{where}: key {key!r} = {v} is not a finite number")
    for key in NONNEGATIVE:
        v = _get(cfg, key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v < 0:
            raise ScenarioError(f"{where}: key {key!r} = {v:g} must be >= 0 (a negative coupling gain repels)")
    for key in COUNTS:
        v = _get(cfg, key)
        if isinstance(v, int) and not isinstance(v, bool) and v > MAX_COUNT:
            raise ScenarioError(f"{where}: key {key!r} = {v} is more than {MAX_COUNT}")
    dt, seconds = cfg.get("dt"), cfg.get("seconds")
    if isinstance(dt, (int, float)) and not isinstance(dt, bool) and dt > MAX_DT:
        raise ScenarioError(f"{where}: key 'dt' = {dt:g} s is longer than {MAX_DT:g} s (the control step)")
    if isinstance(seconds, (int, float)) and not isinstance(seconds, bool) and seconds > MAX_SECONDS:
        raise ScenarioError(f"{where}: key 'seconds' = {seconds:g} is longer than {MAX_SECONDS:g} s")
    if isinstance(dt, (int, float)) and isinstance(seconds, (int, float)) and dt > 0:
        check_duration(seconds, dt, f"{where}: key 'seconds'")


def check_duration(seconds: float, dt: float, what: str) -> None:
    """ScenarioError unless a run of ``seconds`` has at least MIN_STEPS steps of ``dt``."""
    if seconds < MIN_STEPS * dt:
        raise ScenarioError(f"{what} = {seconds:g} s gives fewer than {MIN_STEPS} steps of dt = {dt:g} s")
