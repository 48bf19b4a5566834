"""The add-on's layers import one way (docs/architecture.md), checked by reading the sources (AST).

Every module of ``atlas_addon`` belongs to a *room* (a sub-package or a top-level module) and every
room to a layer. A module may import its own room and the rooms of lower layers, never a higher
layer and never a peer of its own layer; and it never imports another room inside a function or
class body (a lazy import is how a cycle hides). The one exception is the package entry point
``atlas_addon/__init__.py``: Blender imports it before bpy is usable for the add-on, and the core
must stay importable without bpy, so it imports :mod:`atlas_addon.registration` lazily by design.

A new room (e.g. ``atlas_addon/io/``) fails :func:`test_every_module_has_a_layer` until it is given
a layer here and in docs/architecture.md.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "atlas_addon"

#: room -> layer (higher imports lower). Rooms on one layer are peers and do not import each other.
LAYERS: dict[str, int] = {
    "core": 0,  # bpy-free model maths and plans (stdlib + numpy)
    "log": 0,  # bpy-free logging used by every layer
    "bridge": 1,  # the only foreach_get/foreach_set code
    "preferences": 2,  # add-on preferences (the default model file)
    "character": 3,  # what a character is: its body, model, parameters
    "drivers": 4,  # what drives a built body: native drivers, live correctives
    "rig": 5,  # the generator: builds a body and installs its drivers
    "fit": 6,  # features that work on built characters (peers)
    "export": 6,
    "anim": 6,
    "api": 7,  # the Python API
    "props": 7,  # PropertyGroups (their update callbacks reach character/drivers)
    "operators": 8,
    "ui": 9,
    "registration": 10,  # knows every bpy class; the top
}
#: modules allowed to import lazily (see the module docstring)
LAZY_ENTRY_POINTS = {"atlas_addon/__init__.py"}


def _room_of_module(dotted: str) -> str | None:
    """Room of an ``atlas_addon.*`` module name (None for the package itself or other packages)."""
    parts = dotted.split(".")
    if parts[0] != "atlas_addon" or len(parts) < 2:
        return None
    return parts[1]


def _module_name(path: Path) -> list[str]:
    """Dotted name parts of a source file (``atlas_addon/rig/__init__.py`` -> atlas_addon, rig)."""
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def _targets(path: Path, node: ast.AST) -> list[str]:
    """Absolute ``atlas_addon.*`` module names an import statement refers to."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "atlas_addon"]
    assert isinstance(node, ast.ImportFrom)
    if node.level == 0:
        base = (node.module or "").split(".")
        if base[0] != "atlas_addon":
            return []
    else:
        mod = _module_name(path)
        pkg = mod if path.name == "__init__.py" else mod[:-1]  # the package a relative import starts from
        base = pkg[: len(pkg) - (node.level - 1)]
        if node.module:
            base = base + node.module.split(".")
    dotted = ".".join(base)
    if len(base) == 1:  # `from atlas_addon import x` / `from . import x` at the package root: x is a room
        return [f"{dotted}.{a.name}" for a in node.names]
    return [dotted]


def _imports(path: Path, tree: ast.AST):
    """(line, target module, inside a function/class body) of every add-on import in a module."""
    out = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                out.extend((child.lineno, t, nested) for t in _targets(path, child))
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda))
            visit(child, inner)

    visit(tree, False)
    return out


def _type_checking_lines(tree: ast.AST) -> set[int]:
    """Lines of imports under ``if TYPE_CHECKING:`` (never executed: no runtime edge)."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    lines.add(sub.lineno)
    return lines


def _room_of_file(path: Path) -> str | None:
    parts = _module_name(path)
    return parts[1] if len(parts) > 1 else None


def violations(path: Path, source: str) -> list[str]:
    """Layer violations of one add-on source file (``path`` decides its room)."""
    tree = ast.parse(source, filename=str(path))
    rel = path.relative_to(ROOT).as_posix()
    room = _room_of_file(path)
    skip = _type_checking_lines(tree)
    problems = []
    for line, target, nested in _imports(path, tree):
        if line in skip:
            continue
        dst = _room_of_module(target)
        if dst is None or dst == room:
            continue
        where = f"{rel}:{line} ({room}) imports {target} ({dst})"
        if room is None:  # the package __init__
            if nested and rel not in LAZY_ENTRY_POINTS:
                problems.append(f"{where} inside a function")
            continue
        if nested:
            problems.append(f"{where} inside a function or class: import it at module level")
        if dst not in LAYERS or room not in LAYERS:
            continue  # reported by test_every_module_has_a_layer
        if LAYERS[dst] > LAYERS[room]:
            problems.append(f"{where}: upward (layer {LAYERS[room]} -> {LAYERS[dst]})")
        elif LAYERS[dst] == LAYERS[room]:
            problems.append(f"{where}: peers on layer {LAYERS[room]} do not import each other")
    return problems


def _sources() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_module_has_a_layer():
    rooms = {_room_of_file(p) for p in _sources()} - {None}
    missing = sorted(rooms - set(LAYERS))
    assert not missing, f"give these rooms a layer in tests/unit/test_layers.py and docs/architecture.md: {missing}"


def test_imports_go_one_way_and_never_lazily_between_rooms():
    problems = []
    for path in _sources():
        problems += violations(path, path.read_text())
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    "rel,source,expect",
    [
        ("atlas_addon/drivers/x.py", "from ..rig import builder\n", "upward"),
        ("atlas_addon/drivers/correctives/x.py", "from ...rig import builder\n", "upward"),
        ("atlas_addon/character.py", "def f():\n    from .bridge import mesh_io\n", "inside a function"),
        ("atlas_addon/character.py", "from atlas_addon import api\n", "upward"),
        ("atlas_addon/export/x.py", "from ..anim import y\n", "peers"),
        ("atlas_addon/ui/panels.py", "from .. import character, registration\n", "upward"),
        ("atlas_addon/api.py", "from . import character\nfrom .rig import builder\n", None),
        ("atlas_addon/core/x.py", "def f():\n    from .params import Params\n", None),  # same room
        ("atlas_addon/api.py", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import ui\n", None),
        ("atlas_addon/__init__.py", "def register():\n    from . import registration\n", None),
    ],
)
def test_the_checker_itself(rel, source, expect):
    found = violations(ROOT / rel, source)
    if expect is None:
        assert not found, found
    else:
        assert found and all(expect in f for f in found), found
