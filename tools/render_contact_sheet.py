#!/usr/bin/env python
"""Render contact sheets of the default body with Blender's Workbench engine (bpy as a module).

    .venv/bin/python tools/render_contact_sheet.py                # both sheets into docs/images/
    .venv/bin/python tools/render_contact_sheet.py --model /tmp/m.npz --out-dir /tmp/sheets --scale 0.5

* ``default_contact_sheet.png``: every preset and 8 random prior samples, rest pose, front view.
* ``default_components.png``: the first four skeletal components (front, bones drawn over the body:
  red = longer than in the mean body by > 3 %, blue = shorter) and the first four shape components
  (front and side) at -2 sigma / mean / +2 sigma (like Fig. 15/16 of the ATLAS paper).

Plain mesh objects are built with ``foreach_set`` from the numpy core (no rig); pose = rest.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from atlas_addon.core import Model, Params  # noqa: E402
from atlas_addon.core.model import default_model_path  # noqa: E402

SKIN = (0.80, 0.62, 0.52, 1.0)
SCLERA = (0.93, 0.92, 0.90, 1.0)
IRIS = (0.22, 0.14, 0.08, 1.0)
TONGUE = (0.70, 0.35, 0.38, 1.0)
LABEL = (0.12, 0.12, 0.12, 1.0)
SKELETON = (0.85, 0.15, 0.12, 1.0)


def setup_scene(width: int, height: int):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 100
    scene.display.render_aa = "16"
    sh = scene.display.shading
    sh.light = "STUDIO"
    sh.studio_light = "Default"
    sh.color_type = "MATERIAL"
    sh.show_cavity = True
    sh.cavity_type = "WORLD"
    sh.cavity_ridge_factor = 0.6
    sh.cavity_valley_factor = 0.8
    sh.show_shadows = False
    sh.show_specular_highlight = True
    scene.view_settings.view_transform = "Standard"
    world = bpy.data.worlds.new("atlas_world")
    world.color = (0.93, 0.93, 0.94)
    scene.world = world
    return scene


def material(name: str, rgba):
    import bpy

    m = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    m.diffuse_color = rgba
    m.roughness = 0.6
    return m


def polygon_materials(model: Model, vertices: np.ndarray) -> np.ndarray:
    """Material per polygon: 0 skin, 1 sclera, 2 iris, 3 tongue (eye fronts found geometrically)."""
    sizes, corners = model.polygons
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    first = corners[starts]
    parts = model.metadata["vertex_parts"]
    mat = np.zeros(sizes.size, dtype=np.int32)
    a, b = parts["tongue"]
    mat[(first >= a) & (first < b)] = 3
    site = {n: i for i, n in enumerate(model.end_site_names)}
    for side in ("l", "r"):
        a, b = parts[f"eye_{side}"]
        sel = np.nonzero((first >= a) & (first < b))[0]
        centre = vertices[a:b].mean(axis=0)
        j = model.joint_index(f"eye_{side}")
        fwd = model.end_site_positions(model.rest)[site[f"eye_end_{side}"]] - model.rest.translations[j]
        fwd /= np.linalg.norm(fwd)
        cent = np.array([vertices[corners[starts[p] : starts[p] + sizes[p]]].mean(axis=0) for p in sel])
        d = cent - centre
        cosang = (d @ fwd) / np.linalg.norm(d, axis=1)
        mat[sel] = np.where(cosang > math.cos(math.radians(24)), 2, 1)
    return mat


def add_body(name: str, model: Model, vertices: np.ndarray, location, rotation_z: float = 0.0, mats=None):
    import bpy

    sizes, corners = model.polygons
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32)
    me = bpy.data.meshes.new(name)
    me.vertices.add(vertices.shape[0])
    me.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    me.loops.add(corners.size)
    me.loops.foreach_set("vertex_index", np.ascontiguousarray(corners, dtype=np.int32))
    me.polygons.add(sizes.size)
    me.polygons.foreach_set("loop_start", starts)
    me.polygons.foreach_set("loop_total", np.ascontiguousarray(sizes, dtype=np.int32))
    uv = me.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", np.ascontiguousarray(model.polygon_uvs, dtype=np.float32).ravel())
    me.update(calc_edges=True)
    me.polygons.foreach_set("use_smooth", np.ones(sizes.size, dtype=bool))
    for m in mats or []:
        me.materials.append(m)
    if mats:
        me.polygons.foreach_set("material_index", polygon_materials(model, vertices))
    me.update()
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    ob.rotation_euler = (0.0, 0.0, rotation_z)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def _box(a: np.ndarray, b: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """8 vertices and 6 quads of a square beam from a to b with half-width r."""
    d = b - a
    d = d / max(np.linalg.norm(d), 1e-9)
    u = np.cross(d, [0.0, -1.0, 0.0])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(d, [1.0, 0.0, 0.0])
    u = u / np.linalg.norm(u) * r
    w = np.cross(d, u)
    w = w / np.linalg.norm(w) * r
    ring = np.array([u + w, -u + w, -u - w, u - w])
    verts = np.concatenate([a + ring, b + ring])
    quads = np.array([[0, 1, 2, 3], [7, 6, 5, 4], [0, 4, 5, 1], [1, 5, 6, 2], [2, 6, 7, 3], [3, 7, 4, 0]])
    return verts, quads


def add_skeleton(name: str, model: Model, params: Params, location, mats_rgb) -> None:
    """Bones as beams drawn in front of the body: red = longer than the mean body's, blue = shorter."""
    import bpy

    def bones(p: Params):
        o = model.forward(p, correctives=False)
        t = o.joint_positions
        st = model.end_site_positions(o.skeleton)
        segs = [(t[int(par)], t[j]) for j, par in enumerate(model.joint_parents) if par > 0]
        segs += [(t[int(par)], st[e]) for e, par in enumerate(model.end_site_parents)]
        return segs

    cur, ref = bones(params), bones(Params())
    verts, polys, mat_idx = [], [], []
    for (a, b), (a0, b0) in zip(cur, ref):
        ratio = np.linalg.norm(b - a) / max(np.linalg.norm(b0 - a0), 1e-9)
        v, q = _box(a, b, 0.006)
        polys.append(q + sum(len(x) for x in verts))
        verts.append(v)
        mat_idx += [0 if ratio > 1.03 else (1 if ratio < 0.97 else 2)] * 6
    V = np.concatenate(verts)
    Q = np.concatenate(polys)
    V[:, 1] -= 0.6  # in front of the body (the camera looks along +Y)
    me = bpy.data.meshes.new(name)
    me.vertices.add(V.shape[0])
    me.vertices.foreach_set("co", V.astype(np.float32).ravel())
    me.loops.add(Q.size)
    me.loops.foreach_set("vertex_index", Q.astype(np.int32).ravel())
    me.polygons.add(Q.shape[0])
    me.polygons.foreach_set("loop_start", (np.arange(Q.shape[0]) * 4).astype(np.int32))
    me.polygons.foreach_set("loop_total", np.full(Q.shape[0], 4, dtype=np.int32))
    me.update(calc_edges=True)
    for m in mats_rgb:
        me.materials.append(m)
    me.polygons.foreach_set("material_index", np.array(mat_idx, dtype=np.int32))
    me.update()
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)


def add_label(text: str, location, size: float, mat):
    import bpy

    cu = bpy.data.curves.new("label", type="FONT")
    cu.body = text
    cu.size = size
    cu.align_x = "CENTER"
    cu.align_y = "TOP"
    ob = bpy.data.objects.new("label", cu)
    ob.location = location
    ob.rotation_euler = (math.pi / 2, 0.0, 0.0)  # face the camera (looking along +Y)
    cu.materials.append(mat)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def add_camera(scene, x0: float, x1: float, z0: float, z1: float):
    import bpy

    cam = bpy.data.cameras.new("cam")
    cam.type = "ORTHO"
    w, h = x1 - x0, z1 - z0
    aspect = scene.render.resolution_x / scene.render.resolution_y
    cam.ortho_scale = max(w, h * aspect)
    ob = bpy.data.objects.new("cam", cam)
    ob.location = ((x0 + x1) / 2, -30.0, (z0 + z1) / 2)
    ob.rotation_euler = (math.pi / 2, 0.0, 0.0)
    cam.clip_end = 100.0
    scene.collection.objects.link(ob)
    scene.camera = ob


def render(scene, path: Path) -> None:
    import bpy

    path.parent.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    print(f"[render] wrote {path}")


def mats():
    return [material("skin", SKIN), material("sclera", SCLERA), material("iris", IRIS), material("tongue", TONGUE)]


def rest_vertices(model: Model, params: Params) -> np.ndarray:
    return model.forward(params, correctives=False).vertices


def contact_sheet(model: Model, out: Path, scale: float) -> None:
    items = [(n, p) for n, p in model.presets.items()]
    items += [(f"sample {s}", model.sample_params(seed=s)) for s in range(8)]
    per_row = 9
    rows = math.ceil(len(items) / per_row)
    dx, dz = 1.2, 2.45
    top, bottom = 2.12, -0.3
    height = (rows - 1) * dz + top - bottom
    scene = setup_scene(int(3000 * scale), int(3000 * scale * height / (per_row * dx)))
    ms = mats()
    lab = material("label", LABEL)
    for i, (name, p) in enumerate(items):
        r, c = divmod(i, per_row)
        v = rest_vertices(model, p)
        h = float(v[:13380, 2].max() - v[:13380, 2].min())
        loc = (c * dx, 0.0, -r * dz)
        add_body(name, model, v, loc, mats=ms)
        add_label(f"{name.replace('_', ' ')}\n{h:.2f} m", (loc[0], -0.5, loc[2] - 0.06), 0.085, lab)
    add_camera(scene, -dx / 2, per_row * dx - dx / 2, -(rows - 1) * dz + bottom, top)
    render(scene, out)


def component_sheet(model: Model, out: Path, scale: float) -> None:
    cols = []
    for k in range(4):
        for s in (-2.0, 0.0, 2.0):
            z = np.zeros(model.num_skeleton)
            z[k] = s
            cols.append(("skeleton", k, s, Params(skeleton=z)))
    shape_cols = []
    for k in range(4):
        for s in (-2.0, 0.0, 2.0):
            z = np.zeros(model.num_shape)
            z[k] = s
            shape_cols.append(("shape", k, s, Params(shape=z)))
    dx, dz = 1.15, 2.45
    per_row = 12
    top, bottom = 2.12, -0.3
    rows = [(cols, 0.0), (shape_cols, 0.0), (shape_cols, math.pi / 2)]
    width = per_row * dx + 0.6
    scene = setup_scene(int(3200 * scale), int(3200 * scale * ((len(rows) - 1) * dz + top - bottom) / width))
    ms = mats()
    lab = material("label", LABEL)
    bone_mats = [
        material("longer", (0.85, 0.1, 0.08, 1.0)),
        material("shorter", (0.1, 0.25, 0.9, 1.0)),
        material("same", (0.25, 0.25, 0.25, 1.0)),
    ]
    for r, (row, rot) in enumerate(rows):
        for c, (kind, k, s, p) in enumerate(row):
            v = rest_vertices(model, p)
            h = float(v[:13380, 2].max() - v[:13380, 2].min())
            x = c * dx + (c // 3) * 0.2
            loc = (x, 0.0, -r * dz)
            add_body(f"{kind}{k}{s}", model, v, loc, rotation_z=rot, mats=ms)
            if kind == "skeleton":
                add_skeleton(f"bones{k}{s}", model, p, loc, bone_mats)
            tag = "mean" if s == 0 else f"{s:+.0f}\u03c3"
            extra = f"\n{h:.2f} m" if kind == "skeleton" else ("\nside" if rot else "")
            add_label(f"{kind} {k} {tag}{extra}", (x, -0.5, loc[2] - 0.06), 0.08, lab)
    add_camera(scene, -dx / 2, width - dx / 2, -(len(rows) - 1) * dz + bottom, top)
    render(scene, out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=default_model_path())
    ap.add_argument("--out-dir", type=Path, default=REPO / "docs" / "images")
    ap.add_argument("--scale", type=float, default=1.0, help="resolution scale")
    ap.add_argument("--only", choices=["contact", "components"])
    args = ap.parse_args(argv)
    model = Model.from_file(args.model)
    if args.only in (None, "contact"):
        contact_sheet(model, args.out_dir / "default_contact_sheet.png", args.scale)
    if args.only in (None, "components"):
        component_sheet(model, args.out_dir / "default_components.png", args.scale)
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
