"""Fit an ATLAS character to one photo without a UI.

Run from the project root with the bpy module (the project venv) or inside Blender::

    .venv/bin/python headless/fit_image.py IMAGE --out DIR [--mask MASK.png] [--keypoints KP.json] [--focal-px F]
    blender --background --factory-startup --python headless/fit_image.py -- IMAGE --out DIR ...

Writes ``DIR/fit.json`` (schema in docs/fitting.md: params, camera, seconds, keypoint_error_px,
mask_iou, model), ``DIR/fit.blend`` (the character, ``ATLAS_fit_camera`` as the scene camera at the
photo's resolution, the photo as its background) and ``DIR/overlay.png`` (the photo with the fitted
silhouette outline in green, target keypoints as red dots, fitted keypoints as cyan rings).
Without ``--keypoints`` the optional MediaPipe detector runs (``pip install mediapipe==0.10.21``).
``--focal-mm`` gives the lens on a 36 mm sensor instead of pixels; neither = estimate.
Exits with status 2 and a message on bad inputs (nothing is written then).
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


def _argv(argv: list[str] | None) -> list[str]:
    if argv is not None:
        return argv
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1 :]
    if sys.argv and sys.argv[0].endswith("fit_image.py"):
        return sys.argv[1:]
    return []


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="fit_image.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("image", help="photo of one person (PNG, JPEG, EXR, ...)")
    ap.add_argument("--out", default="out/fit", help="output directory (default: out/fit)")
    ap.add_argument("--mask", help="person mask (non-zero = person), same size as the image")
    ap.add_argument("--keypoints", help="keypoints JSON (COCO-17, OpenPose BODY_25, BlazePose-33)")
    focal = ap.add_mutually_exclusive_group()
    focal.add_argument("--focal-px", type=float, help="focal length in pixels (default: estimate)")
    focal.add_argument("--focal-mm", type=float, help="focal length in mm on a 36 mm sensor")
    ap.add_argument("--model", help="ATLAS model file (.npz); default: the built-in body")
    ap.add_argument("--name", default="ATLAS", help="object name of the character")
    return ap.parse_args(_argv(argv))


def progress(msg: str) -> None:
    print(f"[atlas] {msg}", flush=True)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    progress("importing bpy and the add-on")
    import bpy

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core.errors import AtlasError
    from atlas_addon.core.fitting import focal_mm_to_px
    from atlas_addon.core.fitting.overlay import draw_overlay
    from atlas_addon.fit import images
    from headless.environment import peak_rss_mb

    atlas_addon.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    out_dir = Path(args.out).resolve()
    try:
        focal = args.focal_px
        if args.focal_mm is not None:
            w, h = images.image_size(args.image)
            focal = focal_mm_to_px(args.focal_mm, w, h)
        rig = None
        if args.model:
            rig = api.create_human(bpy.context, model=args.model, name=args.name)
        last = {"stage": None, "pct": -10}

        def report(step):
            pct = int(100 * step.fraction)
            if step.stage != last["stage"] or pct >= last["pct"] + 10:
                last["stage"], last["pct"] = step.stage, pct
                progress(f"{pct:3d}% {step.stage}: {step.message}")

        t0 = time.perf_counter()
        res = api.fit_image(rig, args.image, args.mask, args.keypoints, focal, progress=report)
        rig = res.applied_to
        progress(
            f"fit in {res.seconds:.1f} s: keypoint error {res.keypoint_error_px:.2f} px, "
            f"mask IoU {'n/a' if res.mask_iou is None else f'{res.mask_iou:.3f}'}, "
            f"focal {res.camera.focal_px:.0f} px{' (estimated)' if res.focal_estimated else ''}"
        )
        for note in res.notes:
            progress(f"note: {note}")
        model = api.model_of(rig)
        out_dir.mkdir(parents=True, exist_ok=True)
        doc = res.to_json(model)
        (out_dir / "fit.json").write_text(json.dumps(doc, indent=1))
        h, w = res.fitted_mask.shape  # the overlay is drawn at the size the fit ran at
        photo = images.read_image(args.image, (w, h))
        work = res.rescaled(w, h)
        kp = work.target
        over = draw_overlay(photo, res.fitted_mask, kp.xy, kp.confidence > 0, work.projected_keypoints)
        images.write_png(out_dir / "overlay.png", over)
        api.use_fit_camera(rig, bpy.context.scene)
        bpy.ops.wm.save_as_mainfile(filepath=str(out_dir / "fit.blend"), compress=True)
        peak = peak_rss_mb()
        progress(f"total {time.perf_counter() - t0:.1f} s" + ("" if peak is None else f" (peak RSS {peak:.0f} MB)"))
    except AtlasError as exc:
        progress(f"error: {exc}")
        return 2
    for name in ("fit.json", "fit.blend", "overlay.png"):
        progress(f"wrote {out_dir / name}")
    return 0


if __name__ == "__main__":
    from headless.environment import require

    require("numpy", "bpy", script="fit_image.py")
    # Not sys.exit: bpy 4.2 segfaults and 4.5 hangs in their C exit handlers (atlas_addon/bpy_exit.py).
    from atlas_addon.bpy_exit import run_and_exit

    run_and_exit(main)
