#!/usr/bin/env python
"""Contact sheet of a retargeted motion (docs/animation.md), Workbench, bpy as a module.

    .venv/bin/python tools/render_animation_sheet.py [--out docs/images/animation_contact_sheet.png]

A walk cycle authored on the built-in body is written as a *foreign* BVH (CMU joint names, T-posed
rest, Y up, centimetres: ``core.motion_testing.tposed_source``), then
imported with ``api.import_bvh`` (automatic map, root motion scaled by leg length, correctives
baked) onto two identities of different size. Rows: the source skeleton as read from the file, the
smallest preset, the tallest preset; columns: frames across one cycle, seen from the side, on a
common ground line and scale (so the shorter legs cover less ground).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from tools.render_contact_sheet import _box, material, polygon_materials  # noqa: E402

FRAMES = 30  # one cycle at 30 fps
SHOWN = (1, 6, 11, 16, 21, 26)
SKIN = (0.80, 0.62, 0.52, 1.0)


def walk_poses(model) -> tuple[np.ndarray, np.ndarray]:
    """(poses (F, J, 3), root shift (F, 3)) of a simple walk (frame rule: +X = flexion)."""
    J = model.num_joints
    idx = {n: i for i, n in enumerate(model.joint_names)}
    poses = np.zeros((FRAMES, J, 3))
    shift = np.zeros((FRAMES, 3))
    for f in range(FRAMES):
        ph = 2 * math.pi * f / FRAMES
        p = poses[f]
        for side, off, sgn in (("l", 0.0, 1.0), ("r", math.pi, -1.0)):
            s = math.sin(ph + off)
            p[idx[f"hip_{side}"], 0] = 0.42 * s
            p[idx[f"knee_{side}"], 0] = 0.12 + 0.62 * max(0.0, math.sin(ph + off + 0.9)) ** 1.5
            p[idx[f"talocrural_{side}"], 0] = 0.18 * math.sin(ph + off - 0.6)
            p[idx[f"shoulder_{side}"], 0] = -0.3 - 0.3 * s  # arms hang (the rest arm points forward), swing
            p[idx[f"shoulder_{side}"], 2] = -0.62 * sgn  # arms down from the A-pose rest
            p[idx[f"elbow_{side}"], 0] = 0.25 + 0.25 * max(0.0, -s)
        for j in ("spine_02", "spine_03"):
            p[idx[j], 1] = -0.06 * math.sin(ph)
        p[idx["pelvis"], 1] = 0.07 * math.sin(ph)
        p[idx["head"], 0] = 0.05
        shift[f] = (0.0, -1.25 * f / FRAMES, 0.015 * math.cos(2 * ph))
    return poses, shift


def setup(width: int, height: int):
    import bpy

    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.display.render_aa = "16"
    sh = scene.display.shading
    sh.light = "STUDIO"
    sh.studio_light = "Default"
    sh.color_type = "MATERIAL"
    sh.show_cavity = True
    sh.cavity_type = "WORLD"
    sh.show_shadows = False
    scene.view_settings.view_transform = "Standard"
    world = bpy.data.worlds.new("sheet_world")
    world.color = (0.93, 0.93, 0.94)
    scene.world = world
    cam = bpy.data.objects.new("sheet_cam", bpy.data.cameras.new("sheet_cam"))
    cam.data.type = "ORTHO"
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene, cam


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(REPO / "docs" / "images" / "animation_contact_sheet.png"))
    ap.add_argument("--height", type=int, default=300, help="pixel height of one cell")
    args = ap.parse_args()

    import bpy
    import OpenImageIO as oiio

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core import bvh as core_bvh
    from atlas_addon.core import load_model
    from atlas_addon.core.motion_testing import tposed_source

    atlas_addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    model = load_model()
    names = {
        "pelvis": "Hips", "spine_01": "LowerBack", "spine_02": "Spine", "spine_04": "Spine1", "neck_01": "Neck",
        "head": "Head", "clavicle_l": "LeftShoulder", "shoulder_l": "LeftArm", "elbow_l": "LeftForeArm",
        "wrist_l": "LeftHand", "clavicle_r": "RightShoulder", "shoulder_r": "RightArm", "elbow_r": "RightForeArm",
        "wrist_r": "RightHand", "hip_l": "LeftUpLeg", "knee_l": "LeftLeg", "talocrural_l": "LeftFoot",
        "ball_l": "LeftToeBase", "hip_r": "RightUpLeg", "knee_r": "RightLeg", "talocrural_r": "RightFoot",
        "ball_r": "RightToeBase",
    }  # fmt: skip
    names = {k: names[k] for k in model.joint_names if k in names}
    poses, shift = walk_poses(model)
    tmp = Path(tempfile.mkdtemp(prefix="atlas_sheet_"))
    bvh_path = tmp / "walk_cmu_style.bvh"
    tposed_source(model, bvh_path, names=names, poses=poses, root_shift=shift)
    bvh = core_bvh.read_bvh(bvh_path)
    _, pos = core_bvh.bvh_forward(bvh)
    to_blender = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) * 0.01  # Y up cm -> Z up m
    src_pos = pos @ to_blender.T

    scene, cam = setup(round(args.height * 0.62), args.height)
    scene.render.fps = 30
    heights = {n: api.measurements(api.create_human(bpy.context, preset=n, name=f"m_{n}")).height
               for n in model.preset_names}  # fmt: skip
    for o in list(bpy.data.objects):
        if o.name != "sheet_cam":
            bpy.data.objects.remove(o, do_unlink=True)
    small, tall = min(heights, key=heights.get), max(heights, key=heights.get)
    rigs = []
    for n in (small, tall):
        rig = api.create_human(bpy.context, preset=n, name=n)
        res = api.import_bvh(rig, bvh_path)
        print(f"{n} ({heights[n]:.2f} m): {res.summary()}; leg ratio {res.plan['leg_ratio']:.5f}")
        rigs.append(rig)
    skin = material("sheet_skin", SKIN)
    bone_mat = material("sheet_bones", (0.15, 0.25, 0.55, 1.0))
    for rig in rigs:
        body = api.body_of(rig)
        body.data.materials.append(skin)
        mats = [skin, material("sheet_sclera", (0.93, 0.92, 0.9, 1)), material("sheet_iris", (0.2, 0.14, 0.08, 1))]
        mats.append(material("sheet_tongue", (0.7, 0.35, 0.38, 1)))
        body.data.materials.clear()
        for m in mats:
            body.data.materials.append(m)
        body.data.polygons.foreach_set("material_index", polygon_materials(model, model.template))
    # camera: from the left side (+X); per column it follows the *source's* root, the same for every row,
    # so a character whose legs are shorter than the source's lags behind and a longer-legged one leads
    cam.data.ortho_scale = 2.35
    cam.rotation_euler = (math.pi / 2, 0.0, math.pi / 2)
    cells: list[list[np.ndarray]] = [[], [], []]
    out_dir = tmp / "cells"
    out_dir.mkdir()
    parents = bvh.parents
    for row in range(3):
        for f in SHOWN:
            scene.frame_set(f)
            cam.location = (6.0, float(src_pos[f - 1, 0, 1]), 0.95)
            for k, rig in enumerate(rigs):
                vis = row == k + 1
                rig.hide_render = True
                api.body_of(rig).hide_render = not vis
            skel = None
            if row == 0:  # the source skeleton from the file, as beams
                verts, quads = [], []
                p = src_pos[f - 1]
                for j, par in enumerate(parents):
                    if par >= 0:
                        v, q = _box(p[par], p[j], 0.012)
                        quads.append(q + 8 * len(verts))
                        verts.append(v)
                me = bpy.data.meshes.new("skel")
                V = np.concatenate(verts)
                Q = np.concatenate(quads)
                me.from_pydata(V.tolist(), [], Q.tolist())
                me.materials.append(bone_mat)
                skel = bpy.data.objects.new("skel", me)
                scene.collection.objects.link(skel)
            path = out_dir / f"r{row}_f{f:02d}.png"
            scene.render.filepath = str(path)
            bpy.ops.render.render(write_still=True)
            if skel is not None:
                bpy.data.objects.remove(skel, do_unlink=True)
            buf = oiio.ImageBuf(str(path))
            cells[row].append(buf.get_pixels(oiio.FLOAT)[:, :, :3])
    sheet = np.concatenate([np.concatenate(r, axis=1) for r in cells], axis=0)
    sep = np.ones_like(sheet[:2]) * 0.6
    h = args.height
    sheet = np.concatenate([sheet[:h], sep, sheet[h : 2 * h], sep, sheet[2 * h :]], axis=0)
    spec = oiio.ImageSpec(sheet.shape[1], sheet.shape[0], 3, oiio.UINT8)
    outbuf = oiio.ImageBuf(spec)
    outbuf.set_pixels(oiio.ROI(0, sheet.shape[1], 0, sheet.shape[0]), (np.clip(sheet, 0, 1) * 255).astype(np.uint8))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    outbuf.write(args.out)
    print(f"wrote {args.out} ({sheet.shape[1]}x{sheet.shape[0]}); rows: source skeleton, {small}, {tall}")
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
