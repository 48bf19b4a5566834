#!/usr/bin/env python
"""Pictures for docs/artist_controls.md: measured loops on bodies and a hand-pose sheet (Workbench).

    .venv/bin/python tools/render_artist_sheets.py                 # both into docs/images/
    .venv/bin/python tools/render_artist_sheets.py --only hands --scale 0.5 --out-dir /tmp/sheets

* ``measurement_loops.png``: presets front and side, every girth's tape loop (the convex hull of the
  plane section, ``core.measure``) drawn on the body in its colour, the values in cm underneath.
* ``hand_poses.png``: every hand preset (``core.hands``) on the left hand, back and side view, and
  the first hand-basis components at -2σ / +2σ.

Plain mesh objects are built from the numpy core with ``foreach_set`` (no rig), like
``tools/render_contact_sheet.py`` whose scene helpers this reuses.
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
from atlas_addon.core import hands as H  # noqa: E402
from atlas_addon.core.measure import label as measure_label  # noqa: E402
from atlas_addon.core.measure import measurer_for  # noqa: E402
from atlas_addon.core.model import default_model_path  # noqa: E402
from tools.render_contact_sheet import (  # noqa: E402
    LABEL,
    _box,
    add_body,
    add_camera,
    add_label,
    material,
    mats,
    render,
    setup_scene,
)

LOOP_COLOURS = {
    "chest": (0.85, 0.12, 0.10, 1.0),
    "underbust": (0.95, 0.55, 0.05, 1.0),
    "waist": (0.10, 0.55, 0.15, 1.0),
    "hip": (0.10, 0.30, 0.85, 1.0),
    "thigh": (0.55, 0.15, 0.70, 1.0),
    "calf": (0.05, 0.60, 0.65, 1.0),
    "upper_arm": (0.80, 0.10, 0.55, 1.0),
    "neck": (0.45, 0.35, 0.05, 1.0),
}


def _mesh(name: str, V: np.ndarray, Q: np.ndarray, mat_idx: np.ndarray, materials, location=(0.0, 0.0, 0.0)):
    import bpy

    me = bpy.data.meshes.new(name)
    me.vertices.add(V.shape[0])
    me.vertices.foreach_set("co", np.ascontiguousarray(V, dtype=np.float32).ravel())
    me.loops.add(Q.size)
    me.loops.foreach_set("vertex_index", np.ascontiguousarray(Q, dtype=np.int32).ravel())
    me.polygons.add(Q.shape[0])
    me.polygons.foreach_set("loop_start", (np.arange(Q.shape[0]) * 4).astype(np.int32))
    me.polygons.foreach_set("loop_total", np.full(Q.shape[0], 4, dtype=np.int32))
    me.update(calc_edges=True)
    for m in materials:
        me.materials.append(m)
    me.polygons.foreach_set("material_index", np.ascontiguousarray(mat_idx, dtype=np.int32))
    me.update()
    ob = bpy.data.objects.new(name, me)
    ob.location = location
    bpy.context.scene.collection.objects.link(ob)
    return ob


def add_loops(name: str, loops, location, loop_mats: dict, radius: float = 0.0035) -> None:
    """Every tape loop as a closed chain of square beams, slightly outside the surface."""
    names = list(loop_mats)
    verts, quads, idx = [], [], []
    for lp in loops:
        pts = lp.tape
        centre = pts.mean(axis=0)
        pts = centre + (pts - centre) * 1.012  # just outside the skin so the beams show
        for a, b in zip(pts, np.roll(pts, -1, axis=0)):
            v, q = _box(a, b, radius)
            quads.append(q + sum(len(x) for x in verts))
            verts.append(v)
            idx += [names.index(lp.name)] * 6
    _mesh(name, np.concatenate(verts), np.concatenate(quads), np.array(idx), [loop_mats[n] for n in names], location)


def _tilted_camera(scene, x0: float, x1: float, z0: float, z1: float, tilt_deg: float):
    """Orthographic camera looking along +Y, tilted down by ``tilt_deg`` so horizontal loops show
    as ellipses; frames [x0, x1] x [z0, z1] at y = 0."""
    import bpy

    cam = bpy.data.cameras.new("cam")
    cam.type = "ORTHO"
    w, h = x1 - x0, (z1 - z0) * math.cos(math.radians(tilt_deg))
    aspect = scene.render.resolution_x / scene.render.resolution_y
    cam.ortho_scale = max(w, h * aspect)
    ob = bpy.data.objects.new("cam", cam)
    t = math.radians(tilt_deg)
    d = 30.0
    cz = (z0 + z1) / 2
    ob.location = ((x0 + x1) / 2, -d * math.cos(t), cz + d * math.sin(t))
    ob.rotation_euler = (math.pi / 2 - t, 0.0, 0.0)
    cam.clip_end = 100.0
    scene.collection.objects.link(ob)
    scene.camera = ob


def loops_sheet(model: Model, out: Path, scale: float) -> None:
    import bpy

    measurer = measurer_for(model)
    items = [n for n in ("average_female", "average_male", "curvy_female", "heavy_male") if n in model.presets]
    dx = 1.2
    top, bottom = 1.95, -1.05
    views = (-0.35, math.pi / 2)  # three-quarter front, side
    cols = len(views) * len(items)
    width = cols * dx + 0.2
    scene = setup_scene(int(3000 * scale), int(3000 * scale * (top - bottom) / width))
    ms = mats()
    lab = material("label", LABEL)
    loop_mats = {k: material(f"loop_{k}", c) for k, c in LOOP_COLOURS.items()}
    for i, name in enumerate(items):
        p = model.presets[name]
        v = model.forward(p, correctives=False).vertices
        loops = measurer.loops(p)
        d = measurer.measure(p).cm()
        for k, rot in enumerate(views):
            x = (len(views) * i + k) * dx
            add_body(f"{name}{k}", model, v, (x, 0.0, 0.0), rotation_z=rot, mats=ms)
            add_loops(f"loops{name}{k}", loops, (x, 0.0, 0.0), loop_mats, radius=0.0045)
            bpy.context.scene.objects[f"loops{name}{k}"].rotation_euler = (0.0, 0.0, rot)
        text = name.replace("_", " ") + "\n" + f"height {d['height']:.1f}   inseam {d['inseam']:.1f}\n"
        text += "\n".join(f"{measure_label(g).lower()} {d[g]:.1f}" for g in LOOP_COLOURS if g in d)
        add_label(text, ((len(views) * i + 0.5) * dx, -0.6, -0.1), 0.05, lab)
    # colour key along the bottom
    for k, (g, _c) in enumerate(LOOP_COLOURS.items()):
        x = 0.1 + k * (width - 0.4) / len(LOOP_COLOURS)
        v, q = _box(np.array([x - 0.12, 0.0, -0.93]), np.array([x + 0.02, 0.0, -0.93]), 0.012)
        _mesh(f"key_{g}", v, q, np.zeros(q.shape[0], dtype=np.int32), [loop_mats[g]], (0.0, -0.7, 0.0))
        add_label(measure_label(g).lower(), (x + 0.06, -0.7, -0.905), 0.05, lab).data.align_x = "LEFT"
    _tilted_camera(scene, -dx / 2, width - dx / 2, bottom, top, 10.0)
    render(scene, out)


def _hand_mesh(model: Model, side: str):
    """(vertex indices, quads in local indices) of the hand: polygons whose vertices all belong to
    the wrist's subtree or the forearm twist joint (a short stump of the forearm)."""
    lay = H.hand_layout(model, side)
    par = model.joint_parents
    keep = {lay.wrist}
    for j in range(model.num_joints):
        if int(par[j]) in keep:
            keep.add(j)
    keep.add(int(par[lay.wrist]))
    slot = np.argmax(model.skin_weights, axis=1)
    dom = model.skin_indices[np.arange(model.num_vertices), slot]
    inside = np.isin(dom, list(keep))
    sizes, corners = model.polygons
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    quads = np.array([corners[s : s + 4] for s, n in zip(starts, sizes) if n == 4])
    quads = quads[inside[quads].all(axis=1)]
    used = np.unique(quads)
    remap = -np.ones(model.num_vertices, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return used, remap[quads], lay


def _hand_frame(model: Model, lay):
    """(R, origin): the wrist's rest frame (columns: X lateral, Y along the hand, Z palmar)."""
    return model.rest.rotations[lay.wrist], model.rest.translations[lay.wrist]


def hands_sheet(model: Model, out: Path, scale: float) -> None:
    side = "left"
    used, quads, lay = _hand_mesh(model, side)
    R, origin = _hand_frame(model, lay)
    presets = list(H.PRESETS)
    basis = H.hand_basis(model, side)
    ncomp = min(4, basis[2].shape[0]) if basis is not None else 0
    dx, dz = 0.22, 0.3
    cols = max(len(presets), 2 * ncomp)
    rows = 3 if ncomp else 2
    width = cols * dx
    top, bottom = 0.16, -(rows - 1) * dz - 0.16
    scene = setup_scene(int(2800 * scale), int(2800 * scale * (top - bottom) / width))
    skin = material("skin", (0.80, 0.62, 0.52, 1.0))
    lab = material("label", LABEL)

    def place(pose: np.ndarray, x: float, z: float, view: str, name: str) -> None:
        v = model.forward(Params(pose=pose), correctives=True).vertices.astype(np.float64)[used]
        lx, ly, lz = ((v - origin) @ R).T  # in the wrist frame
        ly = ly - 0.085  # centre the hand: wrist above, fingertips below
        if view == "back":  # the back of the hand towards the camera (which looks along +Y), fingers down
            world = np.stack([-lx, lz, -ly], axis=1)
        else:  # looking along the hand's X axis: the curl shows in profile, palm to the right
            world = np.stack([-lz, -lx, -ly], axis=1)
        world += np.array([x, 0.0, z])
        _mesh(name, world, quads, np.zeros(quads.shape[0], dtype=np.int32), [skin])

    for c, name in enumerate(presets):
        pose = H.preset_pose(model, side, name)
        place(pose, c * dx, 0.0, "back", f"back_{name}")
        place(pose, c * dx, -dz, "side", f"side_{name}")
        add_label(name, (c * dx, -0.3, -dz - 0.125), 0.022, lab)
    for k in range(ncomp):
        for j, s in enumerate((-2.0, 2.0)):
            coef = np.zeros(k + 1)
            coef[k] = s
            pose = H.hand_pose_from_coefficients(model, side, coef)
            x = (2 * k + j) * dx
            place(pose, x, -2 * dz, "side" if k % 2 == 0 else "back", f"comp{k}{j}")
            add_label(f"component {k} {s:+.0f}\u03c3", (x, -0.3, -2 * dz - 0.125), 0.018, lab)
    add_camera(scene, -dx / 2, width - dx / 2, bottom, top)
    render(scene, out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=default_model_path())
    ap.add_argument("--out-dir", type=Path, default=REPO / "docs" / "images")
    ap.add_argument("--scale", type=float, default=1.0, help="resolution scale")
    ap.add_argument("--only", choices=["loops", "hands"])
    args = ap.parse_args(argv)
    model = Model.from_file(args.model)
    if args.only in (None, "loops"):
        loops_sheet(model, args.out_dir / "measurement_loops.png", args.scale)
    if args.only in (None, "hands"):
        hands_sheet(model, args.out_dir / "hand_poses.png", args.scale)
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
