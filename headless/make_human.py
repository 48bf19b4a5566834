"""Create an ATLAS human without a UI: a .blend, a Workbench preview PNG and a JSON summary.

Run with the bpy module (the project venv) or inside Blender::

    .venv/bin/python headless/make_human.py --random 7 --pose demo --out out/
    blender --background --factory-startup --python headless/make_human.py -- --preset NAME --out out/

Options: ``--preset NAME`` or ``--random SEED`` (default: the mean body), ``--model PATH`` (an ATLAS
model file; default: the built-in body), ``--params FILE.json`` (full parameters, ``Params.to_dict``
format; applied on top of the identity), ``--expression NAME=VALUE`` (repeatable),
``--pose rest|a|t|demo``, ``--name``, ``--out DIR``,
``--resolution PX`` (preview height, default 1024), ``--no-render``, ``--export fbx,glb,usd``
(through the export module: Unity FBX, web glTF, USD presets; see ``export_files`` and
docs/export.md; ``headless/export.py`` has every export option). Artist controls: ``--measure
height=180,waist=78`` (solve the identity to measurement targets in cm; ``--hold girths|all`` keeps
the untargeted ones), ``--hand fist`` / ``--hand left=point,right=relaxed`` (hand presets), ``--lod
NAME`` (a level of detail of the model for the body mesh; the exports use it too). Prints progress;
exits non-zero with a message on errors (a bad model file, an unknown preset, an unknown
measurement, ...).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

POSES = {"rest": "REST", "a": "A_POSE", "t": "T_POSE", "demo": "DEMO"}
EXPORT_FORMATS = ("fbx", "glb", "usd")
EXPORT_TARGETS = {"fbx": ("FBX", ".fbx"), "glb": ("GLTF", ".glb"), "usd": ("USD", ".usdc")}


def _argv(argv: list[str] | None) -> list[str]:
    if argv is not None:
        return argv
    if "--" in sys.argv:  # blender --background --python make_human.py -- ARGS
        return sys.argv[sys.argv.index("--") + 1 :]
    if sys.argv and sys.argv[0].endswith("make_human.py"):
        return sys.argv[1:]
    return []


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="make_human.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    who = ap.add_mutually_exclusive_group()
    who.add_argument("--preset", help="preset name from the model (default: mean body)")
    who.add_argument("--random", type=int, metavar="SEED", help="random identity from the model prior")
    ap.add_argument("--model", help="ATLAS model file (.npz); default: the built-in body")
    ap.add_argument("--params", help="JSON file with parameters (Params.to_dict format)")
    ap.add_argument(
        "--expression",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set an expression, e.g. --expression mouthSmileLeft=0.5 (repeatable)",
    )
    ap.add_argument("--pose", choices=sorted(POSES), default="rest", help="pose preset (default: rest)")
    ap.add_argument("--name", default="ATLAS", help="object name of the character")
    ap.add_argument("--out", default="out", help="output directory (default: out/)")
    ap.add_argument("--resolution", type=int, default=1024, help="preview height in pixels (default 1024)")
    ap.add_argument("--no-render", action="store_true", help="skip the preview render")
    ap.add_argument("--export", default="", help=f"comma-separated formats to export: {', '.join(EXPORT_FORMATS)}")
    # --- artist controls (issue 14)
    ap.add_argument(
        "--measure",
        default="",
        metavar="NAME=CM,...",
        help="solve the identity to measurement targets in cm, e.g. --measure height=180,waist=78",
    )
    ap.add_argument(
        "--hold", choices=("none", "girths", "all"), default="none", help="keep untargeted measurements (--measure)"
    )
    ap.add_argument(
        "--hand",
        default="",
        metavar="POSE|SIDE=POSE,...",
        help="hand presets, e.g. --hand fist or --hand left=point,right=relaxed",
    )
    ap.add_argument("--lod", default="", help="level of detail of the body mesh (a LOD name of the model)")
    args = ap.parse_args(_argv(argv))
    args.export = [f.strip().lower() for f in args.export.split(",") if f.strip()]
    bad = [f for f in args.export if f not in EXPORT_FORMATS]
    if bad:
        ap.error(f"unknown export format(s): {', '.join(bad)} (choose from {', '.join(EXPORT_FORMATS)})")
    return args


def _hand_args(text: str) -> dict[str, str]:
    """``"fist"`` -> both hands; ``"left=point,right=relaxed"`` -> per side."""
    from atlas_addon.core.errors import ParamsError
    from atlas_addon.core.hands import PRESETS

    out: dict[str, str] = {}
    for part in (x.strip() for x in text.split(",")):
        if not part:
            continue
        side, sep, name = part.partition("=")
        if not sep:
            side, name = "both", part
        side, name = side.strip().lower(), name.strip().lower()
        if side not in ("left", "right", "both"):
            raise ParamsError(f"--hand {part!r}: the side must be left, right or both")
        if name not in (*PRESETS, "rest", "spread"):
            raise ParamsError(f"--hand {part!r}: unknown hand pose (presets: {', '.join(PRESETS)})")
        for s in ("left", "right") if side == "both" else (side,):
            out[s] = name
    return out


def progress(msg: str) -> None:
    print(f"[atlas] {msg}", flush=True)


def export_files(rig, formats: list[str], out_dir: Path, stem: str, verbose: bool = True) -> dict[str, str]:
    """Export the character through the export module (``api.export_character``, docs/export.md):
    ``{stem}.fbx`` with the Unity preset, ``{stem}.glb`` with the web preset, ``{stem}.usdc`` with
    the USD preset; static (the current pose), pose correctives as the character shows them."""
    from atlas_addon import api

    files: dict[str, str] = {}
    for fmt in formats:
        kind, ext = EXPORT_TARGETS[fmt]
        res = api.export_character(rig, out_dir / f"{stem}{ext}", kind, verbose=verbose)
        for w in res.warnings:
            progress(f"warning: {w}")
        files[fmt] = res.path
    return files


def main(argv: list[str] | None = None) -> int:
    t_start = time.perf_counter()
    args = parse_args(argv)
    timings: dict[str, float] = {}
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[name] = round(now - t, 4)
        t = now

    progress("importing bpy and the add-on")
    import bpy

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core import Params
    from atlas_addon.core.errors import AtlasError, ParamsError
    from atlas_addon.core.measure import measure
    from atlas_addon.rig import builder

    lap("import")
    if hasattr(bpy.types.Object, "atlas") and not getattr(atlas_addon.registration, "_registered", False):
        progress("warning: another ATLAS add-on is enabled in this Blender; use --factory-startup")
    atlas_addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    lap("register")

    out_dir = Path(args.out).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        progress(f"loading model {args.model or '(built-in body)'}")
        from atlas_addon import character

        model = character.resolve_model(args.model or "")
        lap("load_model")
        progress(
            f"model '{model.name}': {model.num_vertices} vertices, {model.num_joints} joints, "
            f"{model.num_shape} shape / {model.num_expression} expression / {model.num_skeleton} skeleton "
            f"components, {model.num_attributes} attributes"
        )
        report = builder.BuildReport()
        progress("creating the character")
        rig = api.create_human(
            bpy.context,
            preset=args.preset,
            model=args.model or None,
            seed=args.random,
            name=args.name,
            report=report,
            lod=args.lod or None,
        )
        lap("create_human")
        p = api.get_params(rig)
        if args.params:
            extra = Params.from_dict(json.loads(Path(args.params).read_text()))
            e = extra.resolved(model)
            for field in ("shape", "expression", "skeleton", "skeletal_attributes"):
                if getattr(extra, field).size:
                    setattr(p, field, getattr(e, field))
            if extra.pose.size:
                p.pose = e.pose
            p.global_rotation, p.global_translation = e.global_rotation, e.global_translation
            api.set_params(rig, p)
        if args.expression:
            p = api.get_params(rig)
            for item in args.expression:
                name, _, value = item.partition("=")
                if name not in model.expression_names:
                    raise ParamsError(f"model '{model.name}' has no expression {name!r}")
                try:
                    p.expression[model.expression_names.index(name)] = float(value)
                except ValueError:
                    raise ParamsError(f"--expression {item!r}: the value is not a number") from None
            api.set_params(rig, p)
        solve = None
        if args.measure:
            from atlas_addon.core.measure import parse_targets

            targets = parse_targets(args.measure)  # cm -> m; raises ParamsError for unknown names
            progress(f"solving to {len(targets)} measurement target(s)")
            solve = api.set_measurements(rig, unit="m", hold=None if args.hold == "none" else args.hold, **targets)
            for line in solve.lines():
                progress(f"  {line}")
            lap("measure")
        if args.pose != "rest":
            p = api.get_params(rig)
            p.pose = api.pose_preset(rig, POSES[args.pose])
            api.set_params(rig, p, transform=False)
        hands = _hand_args(args.hand)
        for side, name in hands.items():
            api.hand_pose(rig, side, name)
        if hands:
            progress("hands: " + ", ".join(f"{s} {n}" for s, n in hands.items()))
        p = api.get_params(rig)
        lap("set_params")
        verts = api.evaluated_vertices(rig)
        lap("evaluate")
        m = measure(model, p)
        progress(
            f"height {m.height * 100:.1f} cm, arm span {m.arm_span * 100:.1f} cm, "
            f"leg length {m.leg_length * 100:.1f} cm, shoulder width {m.shoulder_width * 100:.1f} cm"
        )
        girths = {k: v for k, v in m.cm().items() if k in ("chest", "waist", "hip")}
        if girths:
            progress(", ".join(f"{k} {v:.1f} cm" for k, v in girths.items()))

        stem = args.name if args.random is None else f"{args.name}_seed{args.random}"
        files: dict[str, str] = {}
        if not args.no_render:
            from headless.preview import render_png, setup_preview

            progress(f"rendering the Workbench preview ({args.resolution} px)")
            rig.hide_render = True
            setup_preview(bpy.context.scene, verts, resolution=args.resolution)
            png = out_dir / f"{stem}.png"
            render_png(bpy.context.scene, str(png))
            files["png"] = str(png)
            lap("render")
        if args.export:
            progress(f"exporting {', '.join(args.export)}")
            files.update(export_files(rig, args.export, out_dir, stem))
            lap("export")
        blend = out_dir / f"{stem}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=True)
        files["blend"] = str(blend)
        lap("save_blend")
    except AtlasError as exc:
        progress(f"error: {exc}")
        return 2

    summary = {
        "atlas_version": atlas_addon.__version__,
        "blender_version": bpy.app.version_string,
        "model": {
            "name": model.name,
            "path": str(model.path) if model.path else None,
            "vertices": model.num_vertices,
            "joints": model.num_joints,
            "shape": model.num_shape,
            "expression": model.num_expression,
            "skeleton": model.num_skeleton,
            "attributes": model.num_attributes,
            "fingerprint": rig.atlas.fingerprint,
        },
        "identity": {"preset": args.preset, "seed": args.random},
        "pose": args.pose,
        "hands": hands,
        "lod": rig.atlas.lod or "full",
        "body_vertices": len(character.body_of(rig).data.vertices),
        "measure": None
        if solve is None
        else {
            "all_reached": solve.all_reached,
            "seconds": round(solve.seconds, 4),
            "targets_cm": {
                t.name: {
                    "target": round(100 * t.target, 2),
                    "achieved": round(100 * t.achieved, 2),
                    "shortfall": round(100 * t.shortfall, 2),
                    "reached": t.reached,
                }
                for t in solve.targets.values()
            },
        },
        "height_m": m.height,
        "measurements_cm": {k: round(v, 2) for k, v in m.cm().items()},
        "params": p.to_dict(),
        "rig": {
            "bones": report.num_bones,
            "shape_keys": report.num_shape_keys,
            "drivers": report.num_drivers,
            "vertex_groups": report.num_vertex_groups,
        },
        "timings_s": {
            **timings,
            "build_passes": {k: round(v, 4) for k, v in report.timings.items()},
            "total": round(time.perf_counter() - t_start, 4),
        },
        "files": files,
    }
    js = out_dir / f"{stem}.json"
    summary["files"]["json"] = str(js)
    js.write_text(json.dumps(summary, indent=1))
    progress(f"create {timings['create_human']:.3f} s, total {summary['timings_s']['total']:.2f} s")
    for k, v in summary["files"].items():
        progress(f"wrote {k}: {v}")
    return 0


if __name__ == "__main__":
    from headless.environment import require

    require("numpy", "bpy", script="make_human.py")
    # Not sys.exit: bpy 4.2 segfaults and 4.5 hangs in their C exit handlers (atlas_addon/bpy_exit.py).
    from atlas_addon.bpy_exit import run_and_exit

    run_and_exit(main)
