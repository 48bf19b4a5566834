"""Export benchmark (bpy module): time and file size per format and preset, default body.

    python benchmarks/export.py [--frames 10] [--repeat 3] [--no-verify]

For a shaped, expressed, posed static character (live correctives on) and a keyed animation of
``--frames`` frames with baked correctives, prints per format/preset the median export time (with
its stages: sampling, plan, copy, write), the file size, the number of morph targets and the
largest vertex error of the file re-read by the independent readers (docs/export.md). For
reference it also prints what Blender's exporters write when pointed at the character directly
(the main job before the export module): sizes, and why those files are wrong.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

TARGETS = (("FBX", "UNITY"), ("FBX", "UNREAL"), ("GLTF", "WEB"), ("USD", "USD"))


def _character(api, bpy):
    from atlas_addon.core import Params

    rig = api.create_human(bpy.context, preset="athletic_female")
    model = api.model_of(rig)
    p = api.get_params(rig)
    p.pose = api.pose_preset(rig, "DEMO")
    for name, v in (("mouthSmileLeft", 0.35), ("mouthSmileRight", 0.35), ("jawOpen", 0.2)):
        p.expression[model.expression_names.index(name)] = v
    api.set_params(rig, p)
    static = api.get_params(rig)
    rest = Params(shape=static.shape, skeleton=static.skeleton, skeletal_attributes=static.skeletal_attributes)
    return rig, model, static, model.forward(rest, correctives=False).vertices


def _animate(api, bpy, rig, static, frames: int):
    """Key ``frames`` frames (demo pose blended in, root motion) and bake the correctives."""
    demo = static.pose.copy()
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    for f in range(1, frames + 1):
        q = static.copy()
        q.pose = demo * f / frames
        q.global_translation = np.array([0.03 * f, 0.0, 0.0])
        api.set_params(rig, q)
        api.keyframe_params(rig, f)
    anim = []
    for f in range(1, frames + 1):
        scene.frame_set(f)
        anim.append(api.get_params(rig))
    scene.frame_set(1)
    t = time.perf_counter()
    api.bake_correctives(rig, 1, frames)
    print(f"\nbaked correctives of {frames} frames in {time.perf_counter() - t:.2f} s")
    return anim


def _verify(verify, res, model, params, bind, animated, fps):
    if res.format == "USD":
        rb = verify.read_usd(res.path, res.frames)
    elif res.format == "GLTF":
        rb = verify.read_gltf(res.path, bind, res.frames)
    else:
        rb = verify.read_fbx(res.path, res.frames, fps, animated)
    return verify.max_error(rb, [model.forward(p).vertices for p in params])


def _baseline(bpy, rig, body, out: Path) -> dict[str, int]:
    """Blender's exporters on the character itself (what the main job did before the export module)."""
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (rig, body))
    bpy.context.view_layer.objects.active = rig
    sizes = {}
    bpy.ops.export_scene.fbx(filepath=str(out / "plain.fbx"), use_selection=True, add_leaf_bones=False, bake_anim=False)
    bpy.ops.export_scene.gltf(
        filepath=str(out / "plain.glb"), export_format="GLB", use_selection=True, export_animations=False
    )
    bpy.ops.wm.usd_export(filepath=str(out / "plain.usdc"), selected_objects_only=True)
    for name in ("plain.fbx", "plain.glb", "plain.usdc"):
        sizes[name] = (out / name).stat().st_size
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    return sizes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-verify", action="store_true", help="skip re-reading the files")
    args = ap.parse_args()
    import bpy

    import atlas_addon
    from atlas_addon import api, character
    from atlas_addon.export import verify

    atlas_addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rig, model, static, bind = _character(api, bpy)
    fps = bpy.context.scene.render.fps
    print(f"default body: {model.num_vertices} vertices, {model.num_joints} joints, {model.num_expression} expressions")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        base = _baseline(bpy, rig, character.body_of(rig), out)
        print("\nBlender's exporters on the character itself (no export module):")
        for k, v in base.items():
            print(f"  {k:12s} {v / 1e6:7.2f} MB")
        cases = [("static", False)] + ([(f"animation ({args.frames} frames)", True)] if args.frames else [])
        for label, animated in cases:
            params = _animate(api, bpy, rig, static, args.frames) if animated else [static]
            print(f"\n{label}:")
            print(
                f"  {'format':6s} {'preset':7s} {'time':>8s} {'sample':>7s} {'plan':>6s} {'copy':>6s} {'write':>6s}"
                f" {'size':>9s} {'targets':>8s} {'max err':>10s}"
            )
            for fmt, preset in TARGETS:
                times, res = [], None
                for _ in range(max(1, args.repeat)):
                    t = time.perf_counter()
                    res = api.export_character(rig, out / f"bench_{preset.lower()}", fmt, preset, animation=animated)
                    times.append(time.perf_counter() - t)
                tm = res.timings
                err = "" if args.no_verify else f"{_verify(verify, res, model, params, bind, animated, fps):.2e} m"
                print(
                    f"  {fmt:6s} {preset:7s} {statistics.median(times):7.2f}s {tm.get('sample', 0):6.2f}s "
                    f"{tm.get('plan', 0):5.2f}s {tm.get('copy', 0):5.2f}s {tm.get('write', 0):5.2f}s "
                    f"{res.bytes / 1e6:7.2f} MB {sum(res.targets.values()):8d} {err:>10s}"
                )
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
