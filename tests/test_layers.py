"""The house's layers run one way (README, "Layout"), checked on the source, imports inside
functions included:

    base (errors <- schema, protocol) <- plant, controller <- harness <- tuning, identify
    <- commands and the CLI <- the Python API (and the package's face, which re-exports it)

Siblings on one floor do not import each other: the controller never sees the plant (they
meet only through the protocol and the schema), and tuning and identification stay apart.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# tree folder -> the package it installs as (pyproject.toml's package-dir)
FOLDERS = {ROOT / "src" / "lvvactl": "lvvactl", ROOT / "plant": "lvvactl.plant",
           ROOT / "hil": "lvvactl.hil"}
FLOORS = {
    "lvvactl": 0, "lvvactl.errors": 0, "lvvactl.compiled": 0,
    "lvvactl.schema": 1, "lvvactl.protocol": 1,
    "lvvactl.plant": 2, "lvvactl.controller": 2,
    "lvvactl.hil": 3,
    "lvvactl.tuning": 4, "lvvactl.identify": 4,
    "lvvactl.commands": 5, "lvvactl.cli": 5,
    "lvvactl.api": 6,     # the CLI's jobs from Python: it drives the commands
}
# The package's face (src/lvvactl/__init__.py) re-exports the API, loading it when first used:
# it stands on the API's floor (nothing below imports the bare package)
FACE = {"lvvactl": "lvvactl.api"}


def _module(path: Path) -> str:
    for folder, package in FOLDERS.items():
        if path.is_relative_to(folder):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            return ".".join((package, *parts))
    raise AssertionError(path)


def _unit(module: str) -> str:
    """The layer unit a module belongs to: the longest key of FLOORS it lies under."""
    if module in FACE:
        return FACE[module]
    best = max((k for k in FLOORS if module == k or module.startswith(k + ".")), key=len)
    return best


def _sources() -> list[Path]:
    out = []
    for folder, package in FOLDERS.items():
        for p in folder.rglob("*.py"):
            if package == "lvvactl" and p.is_relative_to(ROOT / "src" / "lvvactl") and any(
                    p.is_relative_to(f) for f in FOLDERS if f != folder):
                continue
            out.append(p)
    return sorted(out)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def test_every_source_file_has_a_floor():
    for p in _sources():
        assert _unit(_module(p)) in FLOORS, p


def test_imports_run_down_the_layers_only():
    bad = []
    for p in _sources():
        mine = _unit(_module(p))
        for line, name in _imports(p):
            if name.split(".")[0] in ("plant", "hil"):
                bad.append(f"{p.relative_to(ROOT)}:{line} imports {name} (the tree name, not "
                           "the installed lvvactl.* one)")
                continue
            if not name.startswith("lvvactl"):
                continue
            theirs = _unit(name)
            if theirs == mine or name == "lvvactl":
                continue
            if FLOORS[theirs] >= FLOORS[mine]:
                bad.append(f"{p.relative_to(ROOT)}:{line} ({mine}, floor {FLOORS[mine]}) "
                           f"imports {name} ({theirs}, floor {FLOORS[theirs]})")
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_wrong_import(tmp_path):
    """The checker itself: an upward import is found (so the test above can fail)."""
    assert _unit("lvvactl.plant.model") == "lvvactl.plant"
    assert _unit("lvvactl.controller.cascade") == "lvvactl.controller"
    assert FLOORS[_unit("lvvactl.hil.run")] > FLOORS[_unit("lvvactl.plant.model")]
    f = tmp_path / "x.py"
    f.write_text("def f():\n    from lvvactl.hil import run\n")
    assert _imports(f) == [(2, "lvvactl.hil")]


@pytest.mark.slow
def test_only_the_lvvactl_namespace_is_installed(tmp_path):
    """Outside the tree, `import plant` / `import hil` find nothing; lvvactl.* does."""
    code = ("import importlib.util as u, lvvactl.plant, lvvactl.hil, lvvactl.identify;"
            "print(u.find_spec('plant') is None, u.find_spec('hil') is None)")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["True", "True"], out
