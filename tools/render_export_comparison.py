"""Picture for docs/export.md: a character in Blender next to its exports as independent readers see them.

    python tools/render_export_comparison.py [--out docs/images/export_readback.png] [--resolution 560]

Builds the main job's character (``athletic_female``, demo pose, a smile; live correctives on),
exports USD, glTF (web preset) and FBX (Unity preset), re-reads each file with the readers of
``atlas_addon.export.verify`` (UsdSkel.BakeSkinning, a numpy skinning of the glTF accessors, ufbx
clusters), builds a mesh from what each reader returns and renders everything side by side with
Workbench: the .blend character on the left. Labels give the reader and its largest vertex error
against ``Model.forward``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

SPACING = 0.95  # m between figures
COLORS = {"blend": (0.87, 0.60, 0.47, 1.0), "read": (0.62, 0.70, 0.84, 1.0), "text": (0.08, 0.08, 0.09, 1.0)}


def _material(bpy, name, color):
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = color
    return mat


def _label(bpy, scene, text, x, y, z, mat, size=0.075):
    cu = bpy.data.curves.new(f"label_{text[:8]}", type="FONT")
    cu.body = text
    cu.size = size
    cu.align_x = "CENTER"
    cu.materials.append(mat)
    ob = bpy.data.objects.new(f"label_{text[:8]}", cu)
    ob.location = (x, y, z)
    ob.rotation_euler = (np.pi / 2, 0.0, 0.0)
    ob.display.show_shadows = False  # Workbench: upright labels printed a faint copy of themselves on the floor
    scene.collection.objects.link(ob)
    return ob


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "docs" / "images" / "export_readback.png"))
    ap.add_argument("--resolution", type=int, default=560)
    args = ap.parse_args()
    import bpy

    import atlas_addon
    from atlas_addon import api, character
    from atlas_addon.bridge import mesh_io
    from atlas_addon.core import Params
    from atlas_addon.core import rigplan as rp
    from atlas_addon.export import verify
    from headless.preview import render_png, setup_preview

    atlas_addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    rig = api.create_human(bpy.context, preset="athletic_female")
    model = api.model_of(rig)
    p = api.get_params(rig)
    p.pose = api.pose_preset(rig, "DEMO")
    for name in ("mouthSmileLeft", "mouthSmileRight"):
        p.expression[model.expression_names.index(name)] = 0.35
    api.set_params(rig, p, transform=False)
    p = api.get_params(rig)
    ref = model.forward(p).vertices
    bind = model.forward(
        Params(shape=p.shape, skeleton=p.skeleton, skeletal_attributes=p.skeletal_attributes), correctives=False
    ).vertices
    character.body_of(rig).data.materials[0] = _material(bpy, "blend", COLORS["blend"])
    read_mat, text_mat = _material(bpy, "read", COLORS["read"]), _material(bpy, "text", COLORS["text"])
    sizes, corners, uvs = rp.mesh_topology(model)
    all_pts = [ref]
    figures = [("Blender (.blend)", "ATLAS rig, live correctives", None)]
    with tempfile.TemporaryDirectory() as tmp:
        for fmt, preset, reader in (("USD", "USD", "usd"), ("GLTF", "WEB", "gltf"), ("FBX", "UNITY", "fbx")):
            res = api.export_character(rig, Path(tmp), fmt, preset)
            if reader == "usd":
                rb = verify.read_usd(res.path, res.frames)
            elif reader == "gltf":
                rb = verify.read_gltf(res.path, bind, res.frames)
            else:
                rb = verify.read_fbx(res.path, res.frames, scene.render.fps, False)
            err = verify.max_error(rb, [ref])
            pts = np.zeros_like(ref, dtype=np.float64)
            pts[rb.vertex_map] = rb.points[0]  # file vertices (split at seams for glTF) -> model vertices
            figures.append((f"{Path(res.path).name} → {rb.reader.split(' ')[0]}", f"max error {err * 1e6:.1f} µm", pts))
    for k, (title, sub, pts) in enumerate(figures):
        x = k * SPACING
        if pts is not None:
            shifted = pts + np.array([x, 0.0, 0.0])
            me = mesh_io.create_mesh(f"readback_{k}", shifted, sizes, corners, uvs, smooth=True)
            me.materials.append(read_mat)
            ob = bpy.data.objects.new(f"readback_{k}", me)
            scene.collection.objects.link(ob)
            all_pts.append(shifted)
        y = float(ref[:, 1].min()) - 0.55  # in front of the feet and their shadows
        _label(bpy, scene, title, x, y, 0.09, text_mat)
        _label(bpy, scene, sub, x, y, 0.0, text_mat, size=0.06)
    pts = np.concatenate(all_pts)
    pts = np.concatenate([pts, [[0.0, float(ref[:, 1].min()) - 0.55, -0.02]]])
    setup_preview(
        scene, pts, resolution=args.resolution, aspect=len(figures) * 0.5, azimuth_deg=-8.0, elevation_deg=7.0
    )
    render_png(scene, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
