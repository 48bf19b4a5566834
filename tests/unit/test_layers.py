"""The add-on's layers import one way (docs/architecture.md), checked by reading the sources (AST).

Every module of ``atlas_addon`` belongs to a *room* (a sub-package or a top-level module) and every
room to a layer (:data:`tools.import_graph.LAYERS`, the one table of the architecture). A module may
import its own room and the rooms of lower layers, never a higher layer and never a peer of its own
layer; and it never imports another room inside a function or class body (a lazy import is how a
cycle hides). The one exception is the package entry point ``atlas_addon/__init__.py``: the core must
stay importable without bpy, so it imports :mod:`atlas_addon.registration` lazily by design.

A new room (e.g. ``atlas_addon/io/``) fails :func:`test_every_module_has_a_layer` until it is given
a layer in ``tools/import_graph.py`` and docs/architecture.md.
"""

from __future__ import annotations

import pytest

from tools import import_graph as ig
from tools.import_graph import LAYERS, ROOT, room_of_file, sources, violations


def test_every_module_has_a_layer():
    rooms = {room_of_file(p) for p in sources()} - {None}
    missing = sorted(rooms - set(LAYERS))
    assert not missing, f"give these rooms a layer in tools/import_graph.py and docs/architecture.md: {missing}"


def test_imports_go_one_way_and_never_lazily_between_rooms():
    problems = []
    for path in sources():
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


def test_every_room_is_described_and_in_the_docs():
    doc = (ROOT / "docs" / "architecture.md").read_text()
    for room in LAYERS:
        assert room in ig.ROOMS, room
        assert f"`{room}" in doc, f"docs/architecture.md does not mention the room {room!r}"


def test_the_import_graph_picture_is_up_to_date(tmp_path):
    edges, modules = ig.room_edges()
    prims, w, h = ig.scene(edges, modules)
    ig.write_svg(prims, w, h, tmp_path / "g.svg")
    committed = (ROOT / "docs" / "images" / "import_graph.svg").read_text()
    assert (tmp_path / "g.svg").read_text() == committed, (
        "the imports between rooms changed: run `.venv/bin/python tools/import_graph.py` and commit docs/images/"
    )
