"""One resolver for bundled data and models; users may always pass their own file."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

_PACKAGE_ROOT = Path(str(resources.files("synergait")))
MOCAP_DIR = _PACKAGE_ROOT / "data" / "mocap"
DATA_DIR = _PACKAGE_ROOT / "data"


def _mjcf_dir() -> Path:
    return Path(str(resources.files("synergait.mjcf")))


def resolve_clip(name_or_path: str | Path) -> Path:
    """A shipped clip name (``"walk"``) or a path to a user's clip file."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    for candidate in (MOCAP_DIR / f"{name_or_path}.txt", MOCAP_DIR / str(name_or_path)):
        if candidate.is_file():
            return candidate
    shipped = sorted(p.stem for p in MOCAP_DIR.glob("*.txt"))
    raise FileNotFoundError(f"clip {str(name_or_path)!r}: no such file and no shipped clip of that name "
                            f"(shipped: {', '.join(shipped)})")


def resolve_model(name_or_path: str | Path) -> Path:
    """A bundled MJCF name (``"humanoid"``) or a path to a user's MJCF file."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    candidate = _mjcf_dir() / f"{Path(str(name_or_path)).stem}.xml"
    if candidate.is_file():
        return candidate
    shipped = sorted(p.stem for p in _mjcf_dir().glob("*.xml"))
    raise FileNotFoundError(f"model {str(name_or_path)!r}: no such file and no bundled model of that name "
                            f"(bundled: {', '.join(shipped)})")
