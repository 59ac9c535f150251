"""Architecture contracts: import layers and cycles (import-linter), and one definition per class name.

The library's subpackages live at the repository root and install as ``synergait.*`` through
pyproject's package-dir map, which import-linter cannot follow; so the check lays the installed
layout out in a temporary folder (a copy of the .py files) and lints that.
"""

import ast
import shutil
import subprocess
import sys
import tomllib
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("synergait.learning", "synergait.controllers", "synergait.hardware", "synergait.mjcf")


def _package_dirs() -> dict[str, Path]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapped = {name: ROOT / folder for name, folder in config["package-dir"].items()}
    dirs = {}
    for package in config["packages"]:
        # a subpackage not mapped itself sits under its nearest mapped parent
        parent = max((p for p in mapped if package == p or package.startswith(p + ".")), key=len)
        rest = package[len(parent):].lstrip(".").replace(".", "/")
        dirs[package] = mapped[parent] / rest if rest else mapped[parent]
    return dirs


def _installed_layout(dest: Path) -> Path:
    for package, folder in _package_dirs().items():
        target = dest.joinpath(*package.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for source in folder.glob("*.py"):
            shutil.copy2(source, target / source.name)
    return dest


def test_import_contracts_hold(tmp_path):
    layout = _installed_layout(tmp_path / "layout")
    result = subprocess.run(
        [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports; "
         "sys.exit(lint_imports(config_filename=sys.argv[1], no_cache=True, no_logo=True))",
         str(ROOT / ".importlinter")],
        cwd=layout, env={"PYTHONPATH": str(layout), "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=120,
    )
    assert "Contracts: " in result.stdout, result.stdout + result.stderr
    assert result.returncode == 0, result.stdout + result.stderr


def test_no_class_name_is_defined_twice_in_the_library():
    where = defaultdict(list)
    dirs = _package_dirs()
    for package in LIBRARY:
        for source in sorted(dirs[package].rglob("*.py")):
            for node in ast.walk(ast.parse(source.read_text(), str(source))):
                if isinstance(node, ast.ClassDef):
                    where[node.name].append(str(source.relative_to(ROOT)))
    twice = {name: files for name, files in where.items() if len(files) > 1}
    assert twice == {}


def test_no_library_class_shadows_a_builtin():
    import builtins

    dirs = _package_dirs()
    shadows = []
    for package in LIBRARY:
        for source in sorted(dirs[package].rglob("*.py")):
            for node in ast.walk(ast.parse(source.read_text(), str(source))):
                if isinstance(node, ast.ClassDef) and hasattr(builtins, node.name):
                    shadows.append(f"{source.relative_to(ROOT)}: {node.name}")
    assert shadows == []
