"""Strict JSON for everything synergait prints or writes: standard JSON only (no ``NaN`` /
``Infinity`` tokens, which most JSON readers refuse).

:func:`to_json` maps non-finite floats to ``null`` and warns once naming the keys that held them
(:class:`NonFiniteOutputWarning`); numpy scalars and arrays become numbers and lists, paths
strings. Every command's ``--json`` output and every JSON file a command writes goes through it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np


class NonFiniteOutputWarning(UserWarning):
    """A NaN or infinity was written as JSON ``null``."""


def _clean(obj: Any, where: str, bad: list[str], strict: bool = False) -> Any:
    if isinstance(obj, dict):
        return {str(k): _clean(v, f"{where}.{k}" if where else str(k), bad, strict) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v, f"{where}[{i}]", bad, strict) for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist(), where, bad, strict)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if not math.isfinite(v):
            bad.append(f"{where or '<value>'} ({v})")
            return None
        return v
    if obj is None or isinstance(obj, str):
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _clean(dataclasses.asdict(obj), where, bad, strict)
    if isinstance(obj, Path):
        return str(obj)
    if strict:
        raise TypeError(f"{where or 'value'} of type {type(obj).__name__} is not JSON-ready: {obj!r}")
    return str(obj)


def jsonable(obj: Any, *, strict: bool = False) -> Any:
    """A standard-JSON copy of ``obj``: numpy scalars and arrays to Python, tuples to lists, dataclasses
    to dicts, NaN / inf to None (silently); other types to ``str``, or TypeError with ``strict``
    (a sweep's results file, which must replay exactly)."""
    return _clean(obj, "", [], strict)


def to_json(obj: Any, *, indent: int | None = 2, what: str = "JSON output", **kwargs) -> str:
    """``json.dumps(obj, allow_nan=False)`` after mapping NaN / inf to ``null`` (warning names the
    keys, ``what`` the document) and numpy values to plain ones."""
    bad: list[str] = []
    clean = _clean(obj, "", bad)
    if bad:
        shown = ", ".join(bad[:8]) + (f" and {len(bad) - 8} more" if len(bad) > 8 else "")
        warnings.warn(f"{what}: non-finite value(s) written as null: {shown}", NonFiniteOutputWarning, stacklevel=2)
    return json.dumps(clean, indent=indent, allow_nan=False, **kwargs)


def write_json(path: str | Path, obj: Any, *, indent: int | None = 2) -> Path:
    """Write :func:`to_json` of ``obj`` to ``path`` (the warning names the file)."""
    path = Path(path)
    text = to_json(obj, indent=indent, what=str(path))
    path.write_text(text + "\n")
    return path
