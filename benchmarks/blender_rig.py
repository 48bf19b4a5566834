"""Blender rig benchmarks (bpy module): create-human, slider -> evaluated mesh, pose -> evaluated mesh.

    .venv/bin/python benchmarks/blender_rig.py [--repeat 15] [--model PATH ...]

Measures on the built-in default body when its file exists, on a default-body-sized synthetic model
(~13.9k vertices, 32 shape / 16 skeleton components) and on the small test model. Prints medians
(and the slowest run) of:

* create human (plan + armature + edit bones + mesh + vertex groups + shape keys + params + drivers),
  each pass separately; goal <= 1.0 s on the default body;
* slider change -> evaluated mesh: one surface / expression / skeleton-latent / attribute slider set
  through RNA (as the UI does: the update callback tags the rig), depsgraph evaluation, and reading
  the evaluated vertices back with foreach_get; goal <= 16 ms;
* pose change -> evaluated mesh (one bone rotation set through RNA, as when posing), and the same
  with the armature only (body hidden, so only drivers + pose are evaluated);
* playback: a frame change with one animated bone (mesh / armature only);
* panel redraw cost with a recording layout (all ATLAS panels).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def _stats(samples: list[float]) -> str:
    ms = [s * 1e3 for s in samples]
    return f"median {statistics.median(ms):8.2f} ms   max {max(ms):8.2f} ms   (n={len(ms)})"


class _Layout:
    """A UILayout stand-in that accepts every call: each returns another layout (sub-layouts such as grid_flow,
    operator properties that the panel then sets, ...), so new panels never break the benchmark."""

    def __getattr__(self, name):
        def call(*a, **k):
            return _Layout()  # sub-layouts (row, grid_flow, ...) and operator properties alike

        return call


def bench_model(path: str, label: str, repeat: int) -> dict:
    import bpy

    from atlas_addon import api, character
    from atlas_addon.core import load_model
    from atlas_addon.rig import builder
    from atlas_addon.ui.panels import PANEL_CLASSES

    model = load_model(path)
    print(
        f"\n=== {label}: {model.num_vertices} vertices, {model.num_joints} joints, S={model.num_shape} "
        f"E={model.num_expression} K={model.num_skeleton} A={model.num_attributes}"
    )
    res: dict = {}
    # --- create human (model already loaded & cached: the add-on keeps models in memory)
    times, reports = [], []
    for _ in range(max(3, repeat // 3)):
        bpy.ops.wm.read_homefile(use_empty=True)
        rep = builder.BuildReport()
        t = time.perf_counter()
        rig = api.create_human(bpy.context, model=path, report=rep)
        api.evaluated_vertices(rig)  # first evaluation included: the character is ready to look at
        times.append(time.perf_counter() - t)
        reports.append(rep)
    res["create"] = statistics.median(times)
    print(f"create human (+ first evaluation)  {_stats(times)}")
    passes = {k: statistics.median(r.timings[k] for r in reports) for k in reports[0].timings}
    print("   passes: " + ", ".join(f"{k} {v * 1e3:.1f}" for k, v in passes.items()) + " ms")
    print(
        f"   {reports[0].num_bones} bones, {reports[0].num_shape_keys} shape keys, {reports[0].num_drivers} drivers, "
        f"{reports[0].num_vertex_groups} vertex groups"
    )

    # --- slider changes
    bpy.ops.wm.read_homefile(use_empty=True)
    rig = api.create_human(bpy.context, model=path)
    p = api.get_params(rig)
    p.pose = api.pose_preset(rig, "DEMO")
    p.shape[: min(10, model.num_shape)] = 0.5
    api.set_params(rig, p)
    api.evaluated_vertices(rig)
    a = rig.atlas
    sliders = [
        ("shape", a.shape),
        ("expression", a.expression),
        ("skeleton latent", a.skeleton),
        ("attribute", a.attributes),
    ]
    for name, coll in sliders:
        if not len(coll):
            continue
        samples, eval_only = [], []
        for i in range(repeat):
            t = time.perf_counter()
            coll[0].value = 0.3 + 0.01 * (i % 7)
            dg = bpy.context.evaluated_depsgraph_get()  # evaluates the tagged data
            t1 = time.perf_counter()
            api.evaluated_vertices(rig, dg)
            samples.append(time.perf_counter() - t)
            eval_only.append(t1 - t)
        res[f"slider_{name}"] = statistics.median(samples)
        eval_ms = statistics.median(eval_only) * 1e3
        print(f"slider {name:16s} -> mesh  {_stats(samples)}   (evaluation only {eval_ms:.2f} ms)")

    # --- pose changes
    pb = rig.pose.bones[model.joint_names[min(7, model.num_joints - 1)]]
    body = character.body_of(rig)
    for variant in ("mesh", "armature only"):
        body.hide_viewport = variant != "mesh"
        bpy.context.view_layer.update()
        samples = []
        for i in range(repeat):
            t = time.perf_counter()
            pb.rotation_euler = (0.2 + 0.01 * (i % 5), 0.1, -0.1)  # RNA set tags the pose, as the UI does
            dg = bpy.context.evaluated_depsgraph_get()
            if variant == "mesh":
                api.evaluated_vertices(rig, dg)
            else:
                api.evaluated_joint_matrices(rig, dg)
            samples.append(time.perf_counter() - t)
        res[f"pose_{variant}"] = statistics.median(samples)
        print(f"pose change -> {variant:13s}       {_stats(samples)}")
    body.hide_viewport = False

    # --- playback: one animated bone, frame changes (drivers re-run because the rig is animated)
    scene = bpy.context.scene
    for f in (1, 40):
        pb.rotation_euler = (0.02 * f, 0.0, 0.0)
        pb.keyframe_insert("rotation_euler", frame=f)
    for variant in ("mesh", "armature only"):
        body.hide_viewport = variant != "mesh"
        scene.frame_set(1)
        samples = []
        for f in range(2, 2 + repeat):
            t = time.perf_counter()
            scene.frame_set(f)
            samples.append(time.perf_counter() - t)
        res[f"frame_{variant}"] = statistics.median(samples)
        print(f"playback frame -> {variant:13s}    {_stats(samples)}")
    body.hide_viewport = False
    rig.animation_data.action = None

    # --- panels
    ctx = SimpleNamespace(active_object=rig, scene=bpy.context.scene, view_layer=bpy.context.view_layer)
    for ui in list(rig.atlas.attribute_groups_ui) + list(rig.atlas.expression_groups_ui):
        ui.expanded = True
    samples = []
    for i in range(repeat):
        rig.atlas.skeleton[0].value = 0.01 * i  # new measurement every redraw (cache miss)
        t = time.perf_counter()
        for cls in PANEL_CLASSES:
            if not hasattr(cls, "poll") or cls.poll(ctx):
                cls.draw(SimpleNamespace(layout=_Layout()), ctx)
        samples.append(time.perf_counter() - t)
    res["panels"] = statistics.median(samples)
    print(f"all panels redraw (all groups open)  {_stats(samples)}")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--model", action="append", default=[], help="extra model file(s) to measure")
    args = ap.parse_args(argv)

    import bpy

    import atlas_addon
    from atlas_addon.core.model import default_model_path
    from atlas_addon.core.testing import make_test_model

    atlas_addon.register()
    print(f"Blender {bpy.app.version_string} (bpy module), numpy {np.__version__}")
    tmp = Path(tempfile.mkdtemp(prefix="atlas_bench_"))
    models: list[tuple[str, str]] = []
    if default_model_path().is_file():
        models.append((str(default_model_path()), "default body"))
    else:
        print(
            "NOTE: the default body (atlas_addon/data/atlas_default.npz) is not built yet; measuring synthetic models"
        )
    big = tmp / "synthetic_13k.npz"
    make_test_model(ring=48, rings_per_tube=17, num_shape=32, num_skeleton=16).save(big)
    models.append((str(big), "synthetic default-size"))
    small = tmp / "test_model.npz"
    make_test_model().save(small)
    models.append((str(small), "test model"))
    models += [(m, Path(m).name) for m in args.model]
    results = {}
    for path, label in models:
        results[label] = bench_model(path, label, args.repeat)
    print("\nsummary (median):")
    for label, r in results.items():
        print(
            f"  {label:24s} create {r['create'] * 1e3:7.1f} ms (goal 1000)   "
            f"shape slider {r.get('slider_shape', float('nan')) * 1e3:6.2f} ms (goal 16)   "
            f"skeleton slider {r.get('slider_skeleton latent', float('nan')) * 1e3:6.2f} ms   "
            f"pose {r['pose_mesh'] * 1e3:6.2f} ms   armature only {r['pose_armature only'] * 1e3:6.2f} ms"
        )
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
