#!/usr/bin/env python
"""Before/after images of the trained pose correctives (bpy, Workbench).

    .venv/bin/python tools/render_corrective_comparison.py [--model atlas_addon/data/atlas_default.npz] \
        [--out docs/images] [--size 520]

For each scenario (elbow, knee, hip flexion, shoulder raise, wrist twist) writes
``correctives_<scenario>.png``: three close-ups with the same orthographic camera, left to right
LBS | LBS + correctives | reference. The first two are coloured by their distance to the
reference (white 0 mm -> red >= ``--max-error`` mm); the reference is plain grey.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from atlas_addon.core.model import Model, default_model_path
from tools.correctives.metrics import raise_axis
from tools.correctives.pipeline import strip_correctives
from tools.correctives.reference import ReferenceDeformer
from tools.correctives.report import posed_with, settings_from_metadata


def scenario_list(model: Model, deformer: ReferenceDeformer) -> list[dict]:
    """name, pose, focus joint, view direction (world, camera looks along it), ortho scale."""
    J = model.num_joints
    out = []

    def joint(*names):
        return next((model.joint_index(n) for n in names if n in model.joint_names), None)

    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((J, 3), -np.pi)))
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((J, 3), np.pi)))

    def pose_of(j, ax, deg):  # clipped to the pose limits: the correctives are trained inside them
        p = np.zeros((J, 3))
        p[j, ax] = np.clip(np.radians(deg), lo[j, ax], hi[j, ax])
        return p

    def deg(p, j, ax):
        return f"{abs(np.degrees(p[j, ax])):.0f}°"

    j = joint("elbow_l")
    if j is not None:
        p = pose_of(j, 0, 120)
        out.append(
            dict(name="elbow", title=f"left elbow flexion {deg(p, j, 0)}", pose=p, focus=j, view="flex", scale=0.30)
        )
    j = joint("knee_l")
    if j is not None:
        p = pose_of(j, 0, 120)
        out.append(
            dict(name="knee", title=f"left knee flexion {deg(p, j, 0)}", pose=p, focus=j, view="flex", scale=0.45)
        )
    j = joint("hip_l")
    if j is not None:
        p = pose_of(j, 0, 110)
        out.append(dict(name="hip", title=f"left hip flexion {deg(p, j, 0)}", pose=p, focus=j, view="flex", scale=0.60))
    j = joint("shoulder_l")
    if j is not None:
        ax, sg = raise_axis(model, deformer, j, np.radians(90))
        p = pose_of(j, ax, sg * 90)
        out.append(
            dict(
                name="shoulder",
                title=f"left shoulder raise {deg(p, j, ax)}",
                pose=p,
                focus=j,
                view=np.array([0.0, -1.0, 0.0]),
                scale=0.45,
            )
        )
    j = joint("forearm_twist_l", "wrist_l")
    w = joint("wrist_l")
    if j is not None:
        p = pose_of(j, 1, 90)
        if w is not None and w != j:
            p[w, 1] = np.clip(np.radians(90), lo[w, 1], hi[w, 1])
        out.append(
            dict(
                name="wrist_twist",
                title=f"left forearm twist {deg(p, j, 1)}",
                pose=p,
                focus=w if w is not None else j,
                view=np.array([0.0, -1.0, 0.0]),
                scale=0.35,
            )
        )
    return out


def heat(err_mm: np.ndarray, vmax: float) -> np.ndarray:
    t = np.clip(err_mm / vmax, 0.0, 1.0)[:, None]
    white = np.array([0.92, 0.92, 0.92])
    red = np.array([0.85, 0.05, 0.03])
    rgb = white * (1 - t) + red * t
    return np.concatenate([rgb, np.ones((rgb.shape[0], 1))], axis=1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=default_model_path())
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "images")
    ap.add_argument("--size", type=int, default=520)
    ap.add_argument("--max-error", type=float, default=8.0, help="mm mapped to full red")
    ap.add_argument("--only", default=None, help="comma list of scenario names")
    a = ap.parse_args(argv)

    import bpy

    from atlas_addon.bridge.mesh_io import create_mesh

    model = Model.from_file(a.model)
    ref_s, _ = settings_from_metadata(model)
    base = Model.from_arrays(strip_correctives(model.arrays), model.metadata)
    deformer = ReferenceDeformer(base, ref_s)
    polys = base.polygons
    if polys is None:
        polys = (np.full(base.faces.shape[0], 3, dtype=np.int32), base.faces.reshape(-1))
    sizes, corners = polys
    a.out.mkdir(parents=True, exist_ok=True)

    import OpenImageIO as oiio

    wanted = None if a.only is None else set(a.only.split(","))
    for sc in scenario_list(base, deformer):
        if wanted and sc["name"] not in wanted:
            continue
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = a.size
        scene.render.film_transparent = False
        scene.display.shading.light = "STUDIO"
        scene.display.shading.color_type = "VERTEX"
        scene.display.shading.show_cavity = False
        scene.display.shading.show_specular_highlight = True
        scene.display_settings.display_device = "sRGB"
        scene.view_settings.view_transform = "Standard"
        world = bpy.data.worlds.new("w")
        scene.world = world
        pose = sc["pose"]
        lbs = deformer.lbs(pose)
        ref = deformer.reference(pose)
        cor = posed_with(deformer, model, pose)
        e_l = 1000 * np.linalg.norm(lbs - ref, axis=1)
        e_c = 1000 * np.linalg.norm(cor - ref, axis=1)
        state = base.skeleton(deformer.params(pose))
        focus = state.translations[sc["focus"]]
        view = sc["view"]
        if isinstance(view, str):  # along the joint's flexion axis, camera above or outside the body
            view = state.rotations[sc["focus"]][:, 0].copy()
            if abs(view[2]) > 0.7:
                view = view if view[2] > 0 else -view
            else:
                view = view if view[0] * np.sign(focus[0] + 1e-9) > 0 else -view
        view = view / np.linalg.norm(view)
        panels = []
        for k, (label, x, col) in enumerate(
            (
                ("LBS", lbs, heat(e_l, a.max_error)),
                ("LBS + correctives", cor, heat(e_c, a.max_error)),
                ("reference", ref, None),
            )
        ):
            for ob in list(bpy.data.objects):
                bpy.data.objects.remove(ob)
            me = create_mesh(f"m{k}", x.astype(np.float32), sizes, corners)
            attr = me.color_attributes.new("err", "FLOAT_COLOR", "POINT")
            c = col if col is not None else np.tile([0.72, 0.72, 0.74, 1.0], (x.shape[0], 1))
            attr.data.foreach_set("color", np.ascontiguousarray(c, dtype=np.float32).reshape(-1))
            me.color_attributes.active_color = attr
            ob = bpy.data.objects.new(f"o{k}", me)
            scene.collection.objects.link(ob)
            cam_d = bpy.data.cameras.new("cam")
            cam_d.type = "ORTHO"
            cam_d.ortho_scale = sc["scale"]
            cam_d.clip_end = 20.0
            cam = bpy.data.objects.new("cam", cam_d)
            scene.collection.objects.link(cam)
            scene.camera = cam
            eye = focus + 3.0 * view
            import mathutils

            d = mathutils.Vector((focus - eye).tolist())
            up = "Z" if abs(view[2]) < 0.9 else "Y"
            cam.rotation_euler = d.to_track_quat("-Z", up).to_euler()
            cam.location = eye.tolist()
            path = a.out / f"_panel_{sc['name']}_{k}.png"
            scene.render.filepath = str(path)
            bpy.ops.render.render(write_still=True)
            panels.append((label, path))
        imgs = [oiio.ImageBuf(str(p)) for _, p in panels]
        w, h = a.size, a.size
        bar = 34
        comp = oiio.ImageBuf(oiio.ImageSpec(3 * w, h + bar, 3, oiio.FLOAT))
        oiio.ImageBufAlgo.fill(comp, (1.0, 1.0, 1.0))
        for k, img in enumerate(imgs):
            oiio.ImageBufAlgo.paste(comp, k * w, bar, 0, 0, img, roi=oiio.ROI(0, w, 0, h, 0, 1, 0, 3))
            err = {0: e_l, 1: e_c}.get(k)
            text = (
                (sc["title"] + ": " if k == 0 else "")
                + panels[k][0]
                + (
                    ""
                    if err is None
                    else f"  (max {err.max():.1f} mm, mean {err[err > 0.1].mean() if (err > 0.1).any() else 0:.1f} mm)"
                )
            )
            oiio.ImageBufAlgo.render_text(comp, k * w + 10, 24, text, 17, "", (0.1, 0.1, 0.1))
        out = a.out / f"correctives_{sc['name']}.png"
        comp.write(str(out))
        for _, p in panels:
            p.unlink()
        print(f"wrote {out}  ({sc['title']}; LBS max err {e_l.max():.1f} mm, corrected {e_c.max():.1f} mm)")
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
