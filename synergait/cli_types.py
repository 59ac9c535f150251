"""Argument types and checks for the command line: every option value is judged at parse time.

Each factory returns a function for argparse's ``type=``; it raises
:class:`argparse.ArgumentTypeError`, so argparse prints ``synergait CMD: error: argument --seconds:
must be a finite number > 0, got '-5'`` and exits with code 2 -- before any device, file or GL
context is opened. Checks that need several options at once (``--n-min`` <= ``--n-max``, options
that exclude each other) go in a command's ``check(args)`` function, set with
``parser.set_defaults(check=...)``; it raises :class:`synergait.errors.UsageError` (exit code 2 too).

    p.add_argument("--seconds", type=seconds(), default=20.0)
    p.add_argument("--size", type=size(max_w=640, max_h=480), default="480x360")
    p.add_argument("--video", type=output_file(".mp4"))
"""

from __future__ import annotations

import argparse
import math
import os
import re
from pathlib import Path
from typing import Callable, Iterable, Sequence

from synergait.errors import UsageError

#: Longest simulated duration an option accepts [s] (one day).
MAX_SECONDS = 86400.0

ArgType = Callable[[str], object]


def _named(fn: ArgType, name: str) -> ArgType:
    fn.__name__ = name  # argparse names the type in messages for errors other than ArgumentTypeError
    return fn


def _num(v) -> str:
    return str(v) if isinstance(v, int) else f"{v:g}"


def _bounds_text(lo, hi, lo_open: bool, hi_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {_num(lo)}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {_num(hi)}"
    return ""


def real(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
         hi_open: bool = False) -> ArgType:
    """A finite float within [lo, hi] (open ends with ``lo_open`` / ``hi_open``); NaN and inf refused."""
    def ok(v: float) -> bool:
        return math.isfinite(v) and not (lo is not None and (v < lo or (lo_open and v == lo))) \
            and not (hi is not None and (v > hi or (hi_open and v == hi)))

    return _number("real", "a finite number", _bounds_text(lo, hi, lo_open, hi_open), float, ok)


def integer(lo: int | None = None, hi: int | None = None) -> ArgType:
    """An integer within [lo, hi] (written as digits: ``1.5`` and ``1e3`` are refused)."""
    def ok(v: int) -> bool:
        return not ((lo is not None and v < lo) or (hi is not None and v > hi))

    return _number("integer", "an integer", _bounds_text(lo, hi, False, False), int, ok)


def _number(name: str, what: str, bounds: str, convert, ok) -> ArgType:
    """The argument type ``name``: ``convert(text)`` (ValueError: not a number) that ``ok`` accepts;
    the message says ``must be {what} {bounds}, got '...'`` either way."""
    want = what + (f" {bounds}" if bounds else "")

    def parse(text: str):
        try:
            v = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}") from None
        if not ok(v):
            raise argparse.ArgumentTypeError(f"must be {want}, got {text!r}")
        return v

    return _named(parse, name)


finite_float = real()
positive_float = real(0.0, lo_open=True)
nonneg_float = real(0.0)
unit_interval = real(0.0, 1.0)
positive_int = integer(1)
nonneg_int = integer(0)
seed = integer(0, 2**32 - 1)  # numpy's SeedSequence takes any non-negative int; keep it printable


def int_range(lo: int, hi: int | None = None) -> ArgType:
    """Shorthand for :func:`integer`."""
    return integer(lo, hi)


def seconds(min_s: float = 0.0, max_s: float = MAX_SECONDS) -> ArgType:
    """A duration [s]: finite, at most ``max_s``, and > 0 (``min_s`` = 0) or >= ``min_s``."""
    return _named(real(min_s, max_s, lo_open=min_s == 0.0), "seconds")


_SIZE = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480); ValueError for anything else."""
    m = _SIZE.match(text)
    if not m:
        raise ValueError(f"expected WIDTHxHEIGHT, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def size(max_w: int = 1920, max_h: int = 1080, min_side: int = 16) -> ArgType:
    """A frame size ``WIDTHxHEIGHT`` in pixels, each side in [min_side, max]; returned normalised as
    the string ``"WxH"`` (callers split it on ``x``)."""

    def parse(text: str) -> str:
        try:
            w, h = parse_size(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be WIDTHxHEIGHT in pixels (e.g. 640x360), got {text!r}") from None
        if not (min_side <= w <= max_w and min_side <= h <= max_h):
            raise argparse.ArgumentTypeError(f"must be at least {min_side}x{min_side} and at most {max_w}x{max_h} "
                                             f"(the offscreen frame buffer), got {text!r}")
        return f"{w}x{h}"

    return _named(parse, "size")


def choice_list(choices: Sequence[str] | None = None, item: ArgType | None = None, min_len: int = 1) -> ArgType:
    """A comma-separated list (``"a,b,c"``): each item one of ``choices`` or parsed by ``item``;
    at least ``min_len`` items, no empty ones. Returns the original string (the benchmarks split
    it themselves)."""

    def parse(text: str):
        parts = [p.strip() for p in text.split(",")]
        if len(parts) < min_len or any(p == "" for p in parts):
            raise argparse.ArgumentTypeError(f"must be a comma-separated list of at least {min_len} item(s) "
                                             f"with no empty item, got {text!r}")
        if choices is not None:
            bad = [p for p in parts if p not in choices]
            if bad:
                raise argparse.ArgumentTypeError(f"unknown item {bad[0]!r} in {text!r} "
                                                 f"(choose from {', '.join(choices)})")
        if item is not None:
            for p in parts:
                try:
                    item(p)
                except argparse.ArgumentTypeError as exc:
                    raise argparse.ArgumentTypeError(f"item {p!r} of {text!r}: {exc}") from None
        return text

    return _named(parse, "list")


# --- files -----------------------------------------------------------------------------------------
def _check_parent(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise argparse.ArgumentTypeError(f"cannot write {str(path)!r}: folder {str(parent)!r} does not exist")
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {str(path)!r}: {str(parent)!r} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write {str(path)!r}: folder {str(parent)!r} is not writable")


def check_output_file(text: str, suffixes: Iterable[str] = ()) -> Path:
    """Raise ArgumentTypeError unless ``text`` names a file that can be created or overwritten:
    its folder exists and is writable, it is not a folder itself, its suffix is one of ``suffixes``
    (case-insensitive; any suffix when empty)."""
    suffixes = tuple(s.lower() for s in suffixes)
    if not text or not text.strip():
        raise argparse.ArgumentTypeError("an empty file name")
    path = Path(text).expanduser()
    if suffixes and path.suffix.lower() not in suffixes:
        raise argparse.ArgumentTypeError(f"{text!r} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text!r} exists and is not writable")
    _check_parent(path)
    return path


def output_file(*suffixes: str) -> ArgType:
    """An output file whose folder exists and is writable (see :func:`check_output_file`)."""

    def parse(text: str) -> str:
        return str(check_output_file(text, suffixes))

    return _named(parse, "output file")


def output_dir() -> ArgType:
    """An output folder: an existing writable folder, or a path whose nearest existing ancestor is
    a writable folder (the command creates the rest)."""

    def parse(text: str) -> str:
        if not text or not text.strip():
            raise argparse.ArgumentTypeError("an empty folder name")
        path = Path(text).expanduser()
        if path.exists() and not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} exists and is not a folder")
        probe = path
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir():
            raise argparse.ArgumentTypeError(f"cannot create folder {text!r}: {str(probe)!r} is a file")
        if not os.access(probe, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"cannot write into {str(probe)!r} (not writable)")
        return str(path)

    return _named(parse, "output folder")


def _check_text(path: Path, text: str) -> None:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot read {text!r}: {exc.strerror}") from None
    if b"\x00" in data:
        raise argparse.ArgumentTypeError(f"{text!r} is a binary file, not text")
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not UTF-8 text (byte {exc.start}: "
                                         f"{data[exc.start:exc.start + 1]!r})") from None


def input_file(what: str = "file", text: bool = False, suffixes: Iterable[str] = ()) -> ArgType:
    """An existing readable file; with ``text`` it must also be UTF-8 text (no NUL bytes)."""
    suffixes = tuple(s.lower() for s in suffixes)

    def parse(value: str) -> str:
        path = Path(value).expanduser()
        if not path.exists():
            raise argparse.ArgumentTypeError(f"{what} {value!r} does not exist")
        if not path.is_file():
            raise argparse.ArgumentTypeError(f"{what} {value!r} is not a file")
        if not os.access(path, os.R_OK):
            raise argparse.ArgumentTypeError(f"{what} {value!r} is not readable")
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"{what} {value!r} must end in {' or '.join(suffixes)}")
        if text:
            _check_text(path, value)
        return str(path)

    return _named(parse, what)


def named_or_file(resolve: Callable[[str], Path], what: str) -> ArgType:
    """A shipped name or a user's file, resolved by ``resolve`` (which raises FileNotFoundError
    listing the shipped names); a user's file must be UTF-8 text. Returns the original string."""

    def parse(value: str) -> str:
        if not value.strip():
            raise argparse.ArgumentTypeError(f"an empty {what} name")
        try:
            path = resolve(value)
        except FileNotFoundError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        if Path(value).expanduser().is_file():
            _check_text(path, value)
        return value

    return _named(parse, what)


def clip() -> ArgType:
    """A shipped clip name (``walk``) or a clip file (UTF-8 text)."""
    from synergait.paths import resolve_clip

    return named_or_file(resolve_clip, "clip")


# --- checks over the parsed whole ------------------------------------------------------------------
def _opt(name: str) -> str:
    return "--" + name.replace("_", "-")


def refuse_together(args: argparse.Namespace, *names: str) -> None:
    """UsageError if more than one of the options ``names`` (attribute names) is set (truthy / not None)."""
    given = [n for n in names if getattr(args, n, None) not in (None, False)]
    if len(given) == 2:
        raise UsageError(f"choose {_opt(given[0])} or {_opt(given[1])}, not both")
    if len(given) > 2:
        raise UsageError(f"choose one of {', '.join(_opt(n) for n in given)}, not several")


def require_order(args: argparse.Namespace, lo: str, hi: str, strict: bool = False) -> None:
    """UsageError unless ``args.lo <= args.hi`` (``<`` with ``strict``); None values pass."""
    a, b = getattr(args, lo, None), getattr(args, hi, None)
    if a is None or b is None:
        return
    if a > b or (strict and a == b):
        raise UsageError(f"{_opt(lo)} {a} must be {'<' if strict else '<='} {_opt(hi)} {b}")


def requires(args: argparse.Namespace, option: str, needed: str, why: str = "") -> None:
    """UsageError if ``option`` is set while ``needed`` is not."""
    if getattr(args, option, None) not in (None, False) and getattr(args, needed, None) in (None, False):
        raise UsageError(f"{_opt(option)} needs {_opt(needed)}" + (f" ({why})" if why else ""))


def require_video_support(args: argparse.Namespace, option: str = "video") -> None:
    """UsageError if ``--video`` is given but the optional MP4 writer (imageio-ffmpeg) is missing,
    so a run does not end at its first frame."""
    import importlib.util

    if getattr(args, option, None) and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise UsageError(f"{_opt(option)} needs the optional package imageio-ffmpeg "
                         f"(pip install 'synergait[video]')")


def text(what: str = "value") -> ArgType:
    """Free text that must not be empty or blank (a Ray address, a name)."""

    def parse(value: str) -> str:
        if not value.strip():
            raise argparse.ArgumentTypeError(f"an empty {what}")
        return value

    return _named(parse, what)


def colon_numbers(n_min: int, n_max: int | None = None, *, even: bool = False) -> ArgType:
    """``"T:A:B"``: ``n_min`` .. ``n_max`` finite numbers separated by colons (an even count with
    ``even``); returned as the original string."""

    def parse(value: str) -> str:
        parts = value.split(":")
        count_ok = n_min <= len(parts) <= (n_max or len(parts)) and not (even and len(parts) % 2)
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            numbers = None
        if not count_ok or numbers is None or not all(math.isfinite(v) for v in numbers):
            shape = f"{n_min}" + (f" to {n_max}" if n_max and n_max != n_min else "" if n_max else " or more")
            raise argparse.ArgumentTypeError(f"must be {shape} finite numbers separated by ':'"
                                             f"{' (an even count)' if even else ''}, got {value!r}")
        return value

    return _named(parse, "numbers")


def assignment(keys: Iterable[str] | None = None) -> ArgType:
    """``NAME=VALUE`` with a finite number VALUE (and NAME one of ``keys`` when given)."""
    known = None if keys is None else tuple(keys)

    def parse(value: str) -> str:
        name, sep, number = value.partition("=")
        if not sep or not name:
            raise argparse.ArgumentTypeError(f"must be NAME=VALUE, got {value!r}")
        if known is not None and name not in known:
            import difflib

            hint = difflib.get_close_matches(name, known, 1)
            raise argparse.ArgumentTypeError(f"unknown name {name!r}" + (f" (did you mean {hint[0]!r}?)" if hint else ""))
        try:
            finite_float(number)
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{name}: {exc}") from None
        return value

    return _named(parse, "assignment")


def name_value() -> ArgType:
    """``NAME=VALUE`` with a non-empty NAME and VALUE (any text: the command reads it by NAME's kind)."""
    def parse(value: str) -> tuple[str, str]:
        name, sep, text = value.partition("=")
        if not sep or not name.strip() or not text.strip():
            raise argparse.ArgumentTypeError(f"must be NAME=VALUE, got {value!r}")
        return name.strip(), text.strip()

    return _named(parse, "name_value")


def cycle_spec() -> ArgType:
    """A BVH ``--cycle`` SPEC (auto, auto:N, none, START:END in frames or seconds), checked by the
    parser of :mod:`synergait.learning.cycles`."""

    def parse(value: str) -> str:
        from synergait.learning.cycles import parse_cycle_spec
        from synergait.learning.errors import LearningError

        try:
            parse_cycle_spec(value)
        except LearningError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"--cycle {value!r}: ")
                                             + f" (got {value!r})") from None
        return value

    return _named(parse, "cycle")


def add_bvh_clip_options(p: argparse.ArgumentParser) -> None:
    """``--mapping``, ``--cycle`` and ``--retarget``: how a BVH ``--clip`` is read (the commands that walk a
    clip file; :func:`bvh_clip_options` collects them, :func:`check_bvh_clip_options` refuses them for others)."""
    p.add_argument("--mapping", type=input_file("mapping file", text=True), default=None, metavar="FILE.toml",
                   help="joint mapping for BVH rigs that are not recognised (default: detect the rig)")
    p.add_argument("--cycle", type=cycle_spec(), default=None, metavar="SPEC",
                   help="which part of a BVH clip is the gait: auto (default for gaits), auto:N, START:END "
                        "(frames or seconds, 1.2s:2.3s), none")
    p.add_argument("--retarget", choices=("feet", "angles"), default="feet",
                   help="BVH clips: legs solved from where the feet touch the ground (feet, default) or every "
                        "joint's rotation copied (angles)")


def bvh_clip_options(args: argparse.Namespace) -> dict:
    """The BVH reading options of :func:`add_bvh_clip_options` as keyword arguments."""
    return {"mapping": args.mapping, "cycle": args.cycle, "retarget": args.retarget}


def check_bvh_clip_options(args: argparse.Namespace, clip_option: str = "clip") -> None:
    """UsageError if ``--mapping`` or ``--cycle`` is given while ``--clip`` is not a BVH file."""
    clip = getattr(args, clip_option, None)
    if clip is not None and str(clip).lower().endswith(".bvh"):
        return
    for name in ("mapping", "cycle"):
        if getattr(args, name, None) is not None:
            shown = clip if clip is not None else "walk, the default"
            raise UsageError(f"{_opt(name)} is for a BVH {_opt(clip_option)} (got {_opt(clip_option)} {shown})")


def retype(parser: argparse.ArgumentParser, **types: ArgType) -> None:
    """Give existing options of ``parser`` a type (``retype(p, evals=integer(1))`` for ``--evals``):
    for options that a library module adds to the parser without the CLI's types."""
    actions = {a.dest: a for a in parser._actions}
    for dest, fn in types.items():
        if dest not in actions:
            raise KeyError(f"retype: {parser.prog} has no option with dest {dest!r}")
        actions[dest].type = fn


def type_sweep_options(parser: argparse.ArgumentParser) -> None:
    """Types for the sweep engine's options (``--workers``, ``--address``, ``--out``) where a
    parser has them (:func:`synergait.controllers.sweeps.add_arguments` adds them untyped)."""
    dests = {a.dest for a in parser._actions}
    types = {"workers": integer(0, 4096), "address": text("Ray address"), "out": output_file()}
    retype(parser, **{d: t for d, t in types.items() if d in dests})
