"""Contact sheet of single-image fits: input | overlay | fitted body from another angle.

    .venv/bin/python tools/fit_contact_sheet.py [--out docs/images/fit_examples.png] [--synthetic 3] [--no-photos]

Rows 1..N: synthetic scenes (a studio-lit Workbench render of a sampled body through a random
camera; ground-truth BlazePose-33 keypoints and mask). Then the detector path on the public-domain /
CC0 photos in ``tools/fit_photos/`` (sources in NOTICE): MediaPipe Pose 0.10.21 keypoints and
person mask, focal length estimated. The photo rows need mediapipe (skipped with a note otherwise).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

PHOTOS = ("astronaut.png", "camera.png", "grace_hopper.jpg")
CELL = 300  # px height of a cell


def _resize(img: np.ndarray, height: int) -> np.ndarray:
    h, w = img.shape[:2]
    width = max(1, round(w * height / h))
    ys = ((np.arange(height) + 0.5) * h / height).astype(int)
    xs = ((np.arange(width) + 0.5) * w / width).astype(int)
    return img[ys][:, xs]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(ROOT / "docs" / "images" / "fit_examples.png"))
    ap.add_argument("--synthetic", type=int, default=3)
    ap.add_argument("--no-photos", action="store_true")
    args = ap.parse_args(argv)

    import bpy

    import atlas_addon
    from atlas_addon import api
    from atlas_addon.core import load_model
    from atlas_addon.core.fitting.overlay import draw_overlay
    from atlas_addon.core.fitting.synthetic import synthetic_scene
    from atlas_addon.fit import detect, images
    from atlas_addon.fit.render import MaskRenderer, apply_camera
    from headless.preview import setup_preview

    atlas_addon.register()
    model = load_model()
    tmp = Path(tempfile.mkdtemp(prefix="atlas_sheet_"))

    def shaded(vertices, camera=None, azimuth=-55.0, size=512):
        """Studio-lit Workbench render of a body mesh (through ``camera`` or a side view)."""
        bpy.ops.wm.read_factory_settings(use_empty=True)
        sc = bpy.context.scene
        me = bpy.data.meshes.new("body")
        me.from_pydata(vertices.astype(float).tolist(), [], model.faces.tolist())
        for poly in me.polygons:
            poly.use_smooth = True
        mat = bpy.data.materials.new("skin")
        mat.diffuse_color = (0.8, 0.62, 0.52, 1.0)
        me.materials.append(mat)
        sc.collection.objects.link(bpy.data.objects.new("body", me))
        cam = setup_preview(sc, vertices, resolution=size, azimuth_deg=azimuth, aspect=0.75)
        if camera is not None:
            apply_camera(cam, camera)
            sc.render.resolution_x, sc.render.resolution_y = camera.width, camera.height
        path = tmp / "shaded.png"
        sc.render.filepath = str(path)
        bpy.ops.render.render(write_still=True, scene=sc.name)
        return images.read_image(path)

    rows = []
    captions = []
    for i in range(args.synthetic):
        seed = 200 + i
        scn = synthetic_scene(model, seed, size=512)
        photo = shaded(scn.vertices, scn.camera)
        with MaskRenderer(model, 512, 512) as r:
            mask = r(scn.vertices, scn.camera) >= 0
        d = tmp / f"syn{seed}"
        d.mkdir()
        images.write_png(d / "photo.png", photo)
        images.write_png(d / "mask.png", np.repeat(mask[:, :, None].astype(np.float32), 3, axis=2))
        (d / "kp.json").write_text(json.dumps(scn.keypoints.to_dict()))
        bpy.ops.wm.read_factory_settings(use_empty=True)
        res = api.fit_image(None, str(d / "photo.png"), str(d / "mask.png"), str(d / "kp.json"), scn.camera.focal_px)
        over = draw_overlay(
            photo, res.fitted_mask, scn.keypoints.xy, scn.keypoints.confidence > 0, res.projected_keypoints
        )
        side = shaded(model.forward(res.params).vertices)
        rows.append((photo, over, side))
        captions.append(
            f"synthetic {seed}: IoU {res.mask_iou:.3f}, {res.keypoint_error_px:.1f} px, {res.seconds:.0f} s"
        )
        print(captions[-1], flush=True)
    if not args.no_photos:
        if not detect.detector_available():
            print("mediapipe is not installed: photo rows skipped (pip install mediapipe==0.10.21)")
        else:
            for name in PHOTOS:
                path = ROOT / "tools" / "fit_photos" / name
                bpy.ops.wm.read_factory_settings(use_empty=True)
                res = api.fit_image(None, str(path))
                h, w = res.fitted_mask.shape  # the fit's working size
                photo = images.read_image(path, (w, h))
                work = res.rescaled(w, h)
                kp = work.target
                over = draw_overlay(photo, res.fitted_mask, kp.xy, kp.confidence > 0, work.projected_keypoints)
                side = shaded(model.forward(res.params).vertices)
                rows.append((photo, over, side))
                iou = "—" if res.mask_iou is None else f"{res.mask_iou:.3f}"
                captions.append(f"{name} (detector): IoU vs detector mask {iou}, {res.keypoint_error_px:.1f} px")
                print(captions[-1], flush=True)
    strips = []
    for row in rows:
        cells = [_resize(np.asarray(c, dtype=np.float32)[:, :, :3], CELL) for c in row]
        gap = np.ones((CELL, 6, 3), dtype=np.float32)
        strip = np.concatenate([x for c in cells for x in (c, gap)][:-1], axis=1)
        strips.append(strip)
    width = max(s.shape[1] for s in strips)
    padded = []
    for s in strips:
        pad = np.ones((CELL, width - s.shape[1], 3), dtype=np.float32)
        padded.append(np.concatenate([s, pad], axis=1))
        padded.append(np.ones((6, width, 3), dtype=np.float32))
    sheet = np.concatenate(padded[:-1], axis=0)
    images.write_png(args.out, sheet)
    (Path(args.out).with_suffix(".txt")).write_text("\n".join(captions) + "\n")
    print(f"wrote {args.out} ({sheet.shape[1]}×{sheet.shape[0]})")
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
