#!/usr/bin/env python
"""The add-on's layers and its import graph, read from the sources (stdlib ``ast``; no Blender).

    .venv/bin/python tools/import_graph.py            # docs/images/import_graph.svg and .png

:data:`LAYERS` is the one table of the architecture (docs/architecture.md): every *room* of
``atlas_addon`` (a sub-package or a top-level module) on a layer; a room imports its own room and
lower layers only, never a peer on its layer, and never another room inside a function or class body
(a lazy import is how a cycle hides). ``tests/unit/test_layers.py`` enforces it with
:func:`violations`; this script draws the graph those imports form (rooms that do not exist yet are
drawn dashed: where new feature code goes). The PNG is rendered with OpenImageIO (in ``.venv``).
"""

from __future__ import annotations

import ast
import itertools
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "atlas_addon"

#: room -> layer (higher imports lower). Rooms on one layer are peers and do not import each other.
LAYERS: dict[str, int] = {
    "core": 0,
    "log": 0,
    "bpy_exit": 0,
    "bridge": 1,
    "preferences": 2,
    "character": 3,
    "drivers": 4,
    "rig": 5,
    "fit": 6,
    "export": 6,
    "anim": 6,
    "api": 7,
    "props": 7,
    "operators": 8,
    "ui": 9,
    "registration": 10,
}
#: what each room holds (the second line of its box in the picture)
ROOMS: dict[str, str] = {
    "core": "bpy-free maths + plans",
    "log": "bpy-free logging",
    "bpy_exit": "process exit (bpy module)",
    "bridge": "foreach_get/set only",
    "preferences": "add-on preferences",
    "character": "body, model, params",
    "drivers": "drivers, live correctives",
    "rig": "the generator",
    "fit": "fitting",
    "export": "exporters",
    "anim": "animation import",
    "api": "the Python API",
    "props": "PropertyGroups",
    "operators": "atlas.* operators",
    "ui": "N-panel",
    "registration": "register/unregister",
}
#: modules allowed to import lazily: the package entry point must not import bpy when the bpy-free
#: core is used alone, so it imports the registration inside register()/unregister()
LAZY_ENTRY_POINTS = {"atlas_addon/__init__.py"}


def module_name(path: Path) -> list[str]:
    """Dotted name parts of a source file (``atlas_addon/rig/__init__.py`` -> atlas_addon, rig)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return parts[:-1] if parts[-1] == "__init__" else parts


def room_of_file(path: Path) -> str | None:
    parts = module_name(path)
    return parts[1] if len(parts) > 1 else None


def room_of_module(dotted: str) -> str | None:
    """Room of an ``atlas_addon.*`` module name (None for the package itself or other packages)."""
    parts = dotted.split(".")
    return parts[1] if parts[0] == "atlas_addon" and len(parts) > 1 else None


def _targets(path: Path, node: ast.Import | ast.ImportFrom) -> list[str]:
    """Absolute ``atlas_addon.*`` module names an import statement refers to."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "atlas_addon"]
    if node.level == 0:
        base = (node.module or "").split(".")
        if base[0] != "atlas_addon":
            return []
    else:
        mod = module_name(path)
        pkg = mod if path.name == "__init__.py" else mod[:-1]  # the package a relative import starts from
        base = pkg[: len(pkg) - (node.level - 1)]
        if node.module:
            base = base + node.module.split(".")
    dotted = ".".join(base)
    if len(base) == 1:  # `from atlas_addon import x` / `from . import x` at the package root: x is a room
        return [f"{dotted}.{a.name}" for a in node.names]
    return [dotted]


def imports(path: Path, tree: ast.AST) -> list[tuple[int, str, bool]]:
    """(line, target module, inside a function/class body) of every add-on import of a module;
    imports under ``if TYPE_CHECKING:`` are left out (never executed: no runtime edge)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {s.lineno for s in ast.walk(node) if isinstance(s, (ast.Import, ast.ImportFrom))}
    out: list[tuple[int, str, bool]] = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)) and child.lineno not in skip:
                out.extend((child.lineno, t, nested) for t in _targets(path, child))
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda))
            visit(child, inner)

    visit(tree, False)
    return out


def violations(path: Path, source: str) -> list[str]:
    """Layer violations of one add-on source file (``path`` decides its room)."""
    rel = path.relative_to(ROOT).as_posix()
    room = room_of_file(path)
    problems = []
    for line, target, nested in imports(path, ast.parse(source, filename=str(path))):
        dst = room_of_module(target)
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
            continue  # reported as a room without a layer
        if LAYERS[dst] > LAYERS[room]:
            problems.append(f"{where}: upward (layer {LAYERS[room]} -> {LAYERS[dst]})")
        elif LAYERS[dst] == LAYERS[room]:
            problems.append(f"{where}: peers on layer {LAYERS[room]} do not import each other")
    return problems


def sources() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def room_edges() -> tuple[Counter, dict[str, int]]:
    """(Counter of (from room, to room) -> import statements, room -> module count) of the package."""
    edges: Counter = Counter()
    modules: Counter = Counter()
    for path in sources():
        room = room_of_file(path)
        if room is None:
            continue
        modules[room] += 1
        for _line, target, nested in imports(path, ast.parse(path.read_text())):
            dst = room_of_module(target)
            if dst is not None and dst != room and not nested:
                edges[(room, dst)] += 1
    return edges, dict(modules)


# ------------------------------------------------------------------------------------------ drawing
BOX_W, BOX_H, ROW_H, GAP, MARGIN, ZIGZAG = 150, 40, 74, 40, 30, 95


def layout(rooms: list[str]) -> dict[str, tuple[float, float]]:
    """Top-left corner of every room's box: one row per layer (the top layer first)."""
    rows: dict[int, list[str]] = {}
    for r in sorted(rooms, key=lambda r: list(LAYERS).index(r)):
        rows.setdefault(LAYERS[r], []).append(r)
    width = max(len(v) for v in rows.values()) * (BOX_W + GAP) + 2 * ZIGZAG
    pos = {}
    single = 0
    for i, layer in enumerate(sorted(rows, reverse=True)):
        row = rows[layer]
        x0 = MARGIN + 120 + (width - len(row) * (BOX_W + GAP)) / 2
        if len(row) == 1:  # a column of single rooms zig-zags so edges that skip layers stay visible
            x0 += ZIGZAG * (1 if single % 2 else -1)
            single += 1
        for k, r in enumerate(row):
            pos[r] = (x0 + k * (BOX_W + GAP), MARGIN + i * ROW_H)
    return pos


def _curve(a: tuple[float, float], b: tuple[float, float], n: int = 16) -> list[tuple[float, float]]:
    """A vertical cubic from a (bottom of the importer) to b (top of the imported room)."""
    (x0, y0), (x1, y1) = a, b
    c = max(20.0, (y1 - y0) * 0.45)
    pts = []
    for i in range(n + 1):
        t = i / n
        u = 1 - t
        x = u**3 * x0 + 3 * u * u * t * x0 + 3 * u * t * t * x1 + t**3 * x1
        y = u**3 * y0 + 3 * u * u * t * (y0 + c) + 3 * u * t * t * (y1 - c) + t**3 * y1
        pts.append((x, y))
    return pts


def scene(edges: Counter, modules: dict[str, int]) -> tuple[list[tuple], int, int]:
    """Drawing primitives (kind, ...) and the canvas size."""
    pos = layout(list(LAYERS))
    w = int(max(x for x, _ in pos.values()) + BOX_W + MARGIN)
    h = int(max(y for _, y in pos.values()) + BOX_H + MARGIN + 20)
    prims: list[tuple] = []
    for i, layer in enumerate(sorted(set(LAYERS.values()), reverse=True)):
        prims.append(("text", MARGIN, MARGIN + i * ROW_H + BOX_H / 2 + 5, f"layer {layer}", "#888888", 13))
    # ports: spread the edges of a box along its bottom (out) and top (in) sides
    outs: dict[str, list] = {}
    ins: dict[str, list] = {}
    for src, dst in sorted(edges, key=lambda e: (pos[e[1]][0], pos[e[0]][0])):
        outs.setdefault(src, []).append(dst)
        ins.setdefault(dst, []).append(src)
    for (src, dst), _n in sorted(edges.items()):
        sx, sy = pos[src]
        dx, dy = pos[dst]
        ko, ki = outs[src].index(dst), ins[dst].index(src)
        a = (sx + BOX_W * (ko + 1) / (len(outs[src]) + 1), sy + BOX_H)
        b = (dx + BOX_W * (ki + 1) / (len(ins[dst]) + 1), dy)
        prims.append(("curve", _curve(a, b), "#5577aa"))
        prims.append(("arrow", b, "#5577aa"))
    for room, (x, y) in pos.items():
        exists = room in modules
        fill = "#e8eef8" if LAYERS[room] else "#e6f2e6"
        prims.append(("box", x, y, BOX_W, BOX_H, fill if exists else "#ffffff", "#334466", not exists))
        label = room if exists else f"{room} (planned)"
        prims.append(("text", x + 10, y + 17, label, "#111111" if exists else "#777777", 14))
        prims.append(("text", x + 10, y + 33, ROOMS[room], "#666666", 11))
    return prims, w, h


def write_svg(prims: list[tuple], w: int, h: int, path: Path) -> None:
    out = [
        (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" '
            'font-family="DejaVu Sans, Arial, sans-serif">'
        ),
        f'<rect width="{w}" height="{h}" fill="#ffffff"/>',
    ]
    for p in prims:
        if p[0] == "curve":
            d = "M " + " L ".join(f"{x:.1f} {y:.1f}" for x, y in p[1])
            out.append(f'<path d="{d}" fill="none" stroke="{p[2]}" stroke-width="1.3" opacity="0.8"/>')
        elif p[0] == "arrow":
            (x, y), c = p[1], p[2]
            out.append(
                f'<path d="M {x - 4:.1f} {y - 7:.1f} L {x:.1f} {y:.1f} L {x + 4:.1f} {y - 7:.1f} Z" fill="{c}"/>'
            )
        elif p[0] == "box":
            _, x, y, bw, bh, fill, stroke, dashed = p
            dash = ' stroke-dasharray="5 4"' if dashed else ""
            out.append(
                f'<rect x="{x:.1f}" y="{y:.1f}" width="{bw}" height="{bh}" rx="6" fill="{fill}" '
                f'stroke="{stroke}" stroke-width="1.4"{dash}/>'
            )
        elif p[0] == "text":
            _, x, y, s, c, size = p
            out.append(f'<text x="{x:.1f}" y="{y:.1f}" fill="{c}" font-size="{size}">{s}</text>')
    out.append("</svg>")
    path.write_text("\n".join(out) + "\n")


def write_png(prims: list[tuple], w: int, h: int, path: Path) -> None:
    """The same picture through OpenImageIO (lines, boxes, text), 2x for legibility."""
    import OpenImageIO as oiio
    from OpenImageIO import ImageBufAlgo as A

    s = 2
    buf = oiio.ImageBuf(oiio.ImageSpec(w * s, h * s, 3, oiio.UINT8))
    A.fill(buf, (1.0, 1.0, 1.0))

    def rgb(c: str) -> tuple[float, float, float]:
        return tuple(int(c[i : i + 2], 16) / 255.0 for i in (1, 3, 5))  # type: ignore[return-value]

    for p in prims:
        if p[0] == "curve":
            pts = [(int(x * s), int(y * s)) for x, y in p[1]]
            for (x0, y0), (x1, y1) in itertools.pairwise(pts):
                for o in (0, 1):
                    A.render_line(buf, x0 + o, y0, x1 + o, y1, rgb(p[2]))
        elif p[0] == "arrow":
            (x, y), c = p[1], p[2]
            for k in range(8 * s):
                half = k // 2
                yy = int(y * s) - 8 * s + k
                A.render_line(buf, int(x * s) - half, yy, int(x * s) + half, yy, rgb(c))
        elif p[0] == "box":
            _, x, y, bw, bh, fill, stroke, dashed = p
            x0, y0, x1, y1 = int(x * s), int(y * s), int((x + bw) * s), int((y + bh) * s)
            A.render_box(buf, x0, y0, x1, y1, rgb(fill), fill=True)
            if dashed:
                for xx in range(x0, x1, 18):
                    A.render_line(buf, xx, y0, min(xx + 10, x1), y0, rgb(stroke))
                    A.render_line(buf, xx, y1, min(xx + 10, x1), y1, rgb(stroke))
                for yy in range(y0, y1, 18):
                    A.render_line(buf, x0, yy, x0, min(yy + 10, y1), rgb(stroke))
                    A.render_line(buf, x1, yy, x1, min(yy + 10, y1), rgb(stroke))
            else:
                for o in (0, 1):
                    A.render_box(buf, x0 + o, y0 + o, x1 - o, y1 - o, rgb(stroke), fill=False)
        elif p[0] == "text":
            _, x, y, text, c, size = p
            A.render_text(buf, int(x * s), int(y * s), text, int(size * s), "", rgb(c))
    if not buf.write(str(path)):
        raise RuntimeError(f"could not write {path}: {buf.geterror()}")


def main(argv: list[str]) -> int:
    problems = [v for p in sources() for v in violations(p, p.read_text())]
    for v in problems:
        print(f"layer violation: {v}", file=sys.stderr)
    edges, modules = room_edges()
    missing = sorted(set(modules) - set(LAYERS))
    if missing:
        print(f"rooms without a layer: {missing}", file=sys.stderr)
        return 1
    prims, w, h = scene(edges, modules)
    out = ROOT / "docs" / "images"
    out.mkdir(parents=True, exist_ok=True)
    write_svg(prims, w, h, out / "import_graph.svg")
    write_png(prims, w, h, out / "import_graph.png")
    print(f"{len(modules)} rooms, {len(edges)} room-to-room edges ({sum(edges.values())} import statements)")
    print(f"wrote {out / 'import_graph.svg'} and {out / 'import_graph.png'}")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
