"""One resolver for bundled data and models; users may always pass their own file."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_PACKAGE_ROOT = Path(str(resources.files("synergait")))
MOCAP_DIR = _PACKAGE_ROOT / "data" / "mocap"
DATA_DIR = _PACKAGE_ROOT / "data"


def _mjcf_dir() -> Path:
    return Path(str(resources.files("synergait.mjcf")))


def resolve_bundled(name_or_path: str | Path, folder: Path, suffix: str, what: str) -> Path:
    """A user's file path, or the name of a file bundled in ``folder`` (``<name><suffix>``).

    Raises FileNotFoundError naming ``what`` and listing the bundled names."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    for candidate in (folder / f"{name_or_path}{suffix}", folder / str(name_or_path)):
        if candidate.is_file():
            return candidate
    shipped = sorted(p.stem for p in folder.glob(f"*{suffix}"))
    raise FileNotFoundError(f"{what} {str(name_or_path)!r}: no such file and no shipped {what} of that name "
                            f"(shipped: {', '.join(shipped)})")


def resolve_clip(name_or_path: str | Path) -> Path:
    """A shipped clip name (``"walk"``) or a path to a user's clip file."""
    return resolve_bundled(name_or_path, MOCAP_DIR, ".txt", "clip")


def resolve_model(name_or_path: str | Path) -> Path:
    """A bundled MJCF name (``"humanoid"``) or a path to a user's MJCF file."""
    return resolve_bundled(name_or_path, _mjcf_dir(), ".xml", "model")
