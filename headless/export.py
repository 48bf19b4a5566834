"""Export ATLAS characters without a UI: a .blend's characters, or a parameter file, to FBX/glTF/USD.

Run with the bpy module (the project venv) or inside Blender::

    python headless/export.py --blend scene.blend --format fbx,glb,usd --out exports/
    python headless/export.py --blend scene.blend --character ATLAS --format fbx --preset unreal \\
        --animation --frames 1-120 --out exports/
    python headless/export.py --params body.json --format glb --out exports/
    blender --background --factory-startup --python headless/export.py -- --blend scene.blend --format usd

``--params FILE.json``: one parameter set (``Params.to_dict`` format) for a static character, or an
animation ``{"fps": 30, "frames": [{"frame": 1, "params": {...}}, ...]}`` (each frame keyed on a
new character, then exported with ``--animation``). ``--model PATH`` picks the model file for
``--params`` (default: the built-in body). Every option of ``api.export_character`` is available
(``--correctives auto|on|off``, ``--no-exact``, ``--no-expressions``, ``--shape-targets``,
``--usd-points``, ``--lod NAME``). Prints progress; writes a JSON summary next to the files (``--summary``);
exits 2 with a message on errors (a missing model file, an unwritable folder, a bad option).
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

FORMATS = {"fbx": "FBX", "glb": "GLTF", "gltf": "GLTF", "usd": "USD", "usdc": "USD", "usda": "USD"}


def _argv(argv: list[str] | None) -> list[str]:
    if argv is not None:
        return argv
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1 :]
    if sys.argv and sys.argv[0].endswith("export.py"):
        return sys.argv[1:]
    return []


def _frames(text: str) -> tuple[int, int, int]:
    """'1-120' or '1-120:2' -> (start, end, step)."""
    rng, _, step = text.partition(":")
    a, sep, b = rng.partition("-")
    try:
        start, end = int(a), int(b if sep else a)
        return start, end, int(step or 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames must look like 1-120 or 1-120:2, not {text!r}") from None


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="export.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--blend", help=".blend file whose ATLAS characters are exported")
    src.add_argument("--params", help="JSON parameter file (one Params dict, or an animation)")
    ap.add_argument("--character", action="append", default=[], help="character (armature) name; repeatable")
    ap.add_argument("--model", help="model file for --params (default: the built-in body)")
    ap.add_argument("--name", default="ATLAS", help="character name for --params (default ATLAS)")
    ap.add_argument("--format", default="fbx", help="comma-separated: fbx, glb, gltf, usd, usdc, usda")
    ap.add_argument("--preset", help="unity, unreal (FBX), web (glTF), usd; default: the format's")
    ap.add_argument("--out", default="out", help="output folder (default out/)")
    ap.add_argument("--animation", action="store_true", help="export the frame range (default: the current frame)")
    ap.add_argument("--frames", type=_frames, help="frame range START-END[:STEP] (default: the scene's)")
    ap.add_argument("--correctives", choices=["auto", "on", "off"], default="auto")
    ap.add_argument("--no-exact", action="store_true", help="plain skinning of the bind mesh (no compensation)")
    ap.add_argument("--no-expressions", action="store_true", help="no expression morph targets")
    ap.add_argument("--shape-targets", action="store_true", help="surface shape components as morph targets")
    ap.add_argument("--usd-points", action="store_true", help="USD: time-sampled points instead of UsdSkel")
    ap.add_argument("--lod", help="level of detail to write ('full' or a model LOD; default: the character's)")
    ap.add_argument("--summary", help="JSON summary file (default: OUT/export_summary.json)")
    args = ap.parse_args(_argv(argv))
    fmts = [f.strip().lower() for f in args.format.split(",") if f.strip()]
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        ap.error(f"unknown export format(s): {', '.join(bad) or '(none)'} (choose from {', '.join(FORMATS)})")
    args.formats = fmts
    return args


def progress(msg: str) -> None:
    print(f"[atlas] {msg}", flush=True)


def _character_from_params(bpy, api, args):
    """A new character from a parameter file; an animation is keyed frame by frame."""
    from atlas_addon.core import Params
    from atlas_addon.core.errors import ParamsError

    try:
        data = json.loads(Path(args.params).read_text())
    except (OSError, ValueError) as exc:
        raise ParamsError(f"cannot read the parameter file {args.params}: {exc}") from None
    if isinstance(data, dict) and "frames" in data:
        frames = data["frames"]
        if not frames:
            raise ParamsError(f"{args.params}: 'frames' is empty")
        first = Params.from_dict(frames[0]["params"])
        rig = api.create_human(bpy.context, model=args.model or None, name=args.name, params=first)
        scene = bpy.context.scene
        if "fps" in data:
            scene.render.fps = int(data["fps"])
        numbers = []
        for k, item in enumerate(frames):
            f = int(item.get("frame", k + 1))
            api.set_params(rig, Params.from_dict(item["params"]))
            api.keyframe_params(rig, f)
            numbers.append(f)
        scene.frame_start, scene.frame_end = min(numbers), max(numbers)
        scene.frame_set(scene.frame_start)
        args.animation = True
        return [rig]
    rig = api.create_human(bpy.context, model=args.model or None, name=args.name, params=Params.from_dict(data))
    return [rig]


def main(argv: list[str] | None = None) -> int:
    t0 = time.perf_counter()
    args = parse_args(argv)
    progress("importing bpy and the add-on")
    import bpy

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core import export_plan as ep
    from atlas_addon.core.errors import AtlasError

    atlas_addon.register()
    out = Path(args.out).resolve()
    results = []
    try:
        if args.blend:
            progress(f"opening {args.blend}")
            try:
                bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()))
            except RuntimeError as exc:
                raise AtlasError(f"cannot open {args.blend}: {exc}") from None
            rigs = api.find_characters()
            if args.character:
                missing = [n for n in args.character if n not in {r.name for r in rigs}]
                if missing:
                    raise AtlasError(f"no ATLAS character named {', '.join(missing)} in {args.blend}")
                rigs = [r for r in rigs if r.name in args.character]
            if not rigs:
                raise AtlasError(f"{args.blend} has no ATLAS characters")
        else:
            bpy.ops.wm.read_factory_settings(use_empty=True)
            progress(f"creating the character from {args.params}")
            rigs = _character_from_params(bpy, api, args)
        options = dict(
            animation=args.animation,
            correctives=args.correctives.upper(),
            exact=not args.no_exact,
            expressions=not args.no_expressions,
            shape_targets=args.shape_targets,
            usd_points=args.usd_points,
            lod=args.lod,
        )
        if args.frames:
            options.update(frame_start=args.frames[0], frame_end=args.frames[1], frame_step=args.frames[2])
        for rig in rigs:
            for f in args.formats:
                fmt = FORMATS[f]
                settings = ep.export_settings(fmt, args.preset)
                ext = f".{f}" if f in ("glb", "gltf", "usdc", "usda") else None  # else the preset's
                path = out / ep.export_file_name(rig.name, settings, ext)
                progress(f"exporting '{rig.name}' as {fmt} ({args.preset or 'default preset'})")
                res = api.export_character(rig, path, fmt, args.preset, verbose=True, **options)
                for w in res.warnings:
                    progress(f"warning: {w}")
                progress(f"wrote {res.path} ({res.bytes / 1e6:.2f} MB, {res.seconds:.2f} s)")
                results.append({"character": rig.name, **res.summary()})
    except AtlasError as exc:
        progress(f"error: {exc}")
        return 2
    summary = Path(args.summary) if args.summary else out / "export_summary.json"
    summary.parent.mkdir(parents=True, exist_ok=True)
    summary.write_text(json.dumps({"exports": results, "seconds": round(time.perf_counter() - t0, 3)}, indent=1))
    progress(f"wrote summary {summary}")
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
