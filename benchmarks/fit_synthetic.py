"""Single-image fitting on synthetic scenes with known answers (bpy module: Blender renders the masks).

    .venv/bin/python benchmarks/fit_synthetic.py [--scenes 10] [--size 512] \\
        [--variants main,noise3,kponly,joint,joint3,focal]

Each scene: an identity ``Model.sample_params(seed)``, a random plausible pose, a random camera
(35–85 mm, azimuth all round, elevation ±15°), the ground-truth mask rendered by Blender (Workbench,
the same offscreen renderer the add-on uses) at ``--size``², exact BlazePose-33 keypoints.

Variants (same scenes):

* ``main``: GT keypoints + mask, focal given (the decoupled method: β^k from keypoints, β^s from mask);
* ``noise3``: keypoints with σ = 3 px Gaussian noise, + mask;
* ``kponly``: keypoints only (no mask): the surface shape is the prior's conditional mean;
* ``joint``: everything (β^k, β^s, pose) jointly from keypoints (the SMPLify-X-style ablation);
* ``joint3``: the same from the σ = 3 px keypoints (compare with ``noise3``);
* ``focal``: like ``main`` but the focal length is estimated over the grid.

Prints per scene (main) and per variant: PA-MPJPE over all joints (mm, Procrustes with scale),
PA-PVE over all vertices (mm), mask IoU (Blender re-render), 2D keypoint error (px), seconds,
and the process's peak RAM. Timings are on whatever shares the CPU with this run.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

VARIANTS = ("main", "noise3", "kponly", "joint", "joint3", "focal")


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--model", default=None, help="model file (default: the built-in body)")
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]

    import bpy  # noqa: F401

    from atlas_addon.core import load_model
    from atlas_addon.core.fitting import FitInputs, FitSettings, fit
    from atlas_addon.core.fitting.keypoint_maps import Keypoints2D
    from atlas_addon.core.fitting.metrics import pa_error_mm
    from atlas_addon.core.fitting.silhouette import iou
    from atlas_addon.core.fitting.synthetic import synthetic_scene
    from atlas_addon.fit.render import MaskRenderer

    model = load_model(args.model)
    S = args.size
    print(f"model {model.name}: V={model.num_vertices} J={model.num_joints}; {args.scenes} scenes at {S}²")
    rows: dict[str, list[dict]] = {v: [] for v in variants}
    with MaskRenderer(model, S, S) as render:
        for i in range(args.scenes):
            seed = args.first_seed + i
            sc = synthetic_scene(model, seed, size=S)
            gt_mask = render(sc.vertices, sc.camera) >= 0
            for var in variants:
                kp = sc.keypoints
                if var in ("noise3", "joint3"):
                    rng = np.random.default_rng(seed + 7)
                    kp = Keypoints2D(kp.format, kp.xy + rng.normal(0, 3.0, kp.xy.shape), kp.confidence)
                settings = FitSettings(shape_from_keypoints=var in ("joint", "joint3"))
                inputs = FitInputs(
                    kp,
                    S,
                    S,
                    mask=None if var in ("kponly", "joint", "joint3") else gt_mask,
                    focal_px=None if var == "focal" else sc.camera.focal_px,
                )
                t, c = time.perf_counter(), time.process_time()
                res = fit(model, inputs, render, settings)
                secs = time.perf_counter() - t
                cpu = time.process_time() - c
                out = model.forward(res.params)
                fit_mask = render(out.vertices, res.camera) >= 0
                vis = kp.confidence > 0
                row = {
                    "seed": seed,
                    "mpjpe": pa_error_mm(out.joint_positions, sc.joints),
                    "pve": pa_error_mm(out.vertices, sc.vertices),
                    "iou": iou(fit_mask, gt_mask),
                    "kp": float(np.linalg.norm(res.projected_keypoints[vis] - sc.keypoints.xy[vis], axis=1).mean()),
                    "s": secs,
                    "cpu": cpu,
                    "f_err": 100.0 * (res.camera.focal_px / sc.camera.focal_px - 1.0),
                }
                rows[var].append(row)
                if var == variants[0]:
                    print(
                        f"  scene {seed}: PA-MPJPE {row['mpjpe']:6.1f} mm  PA-PVE {row['pve']:6.1f} mm  "
                        f"IoU {row['iou']:.3f}  kp {row['kp']:5.2f} px  {secs:5.1f} s ({cpu:4.1f} s CPU)  "
                        f"(f {sc.camera.focal_mm:.0f} mm, peak {_peak_mb():.0f} MB)",
                        flush=True,
                    )
    print()
    print(
        f"{'variant':10s} {'PA-MPJPE':>9s} {'PA-PVE':>8s} {'IoU':>6s} {'kp px':>6s} {'s/img':>6s} {'CPU s':>6s}"
        "  (medians; means)"
    )
    for var in variants:
        r = rows[var]
        if not r:
            continue

        def med(k, r=r):
            return statistics.median(x[k] for x in r)

        def mean(k, r=r):
            return statistics.fmean(x[k] for x in r)

        extra = f"  focal err median {med('f_err'):+.1f} %" if var == "focal" else ""
        print(
            f"{var:10s} {med('mpjpe'):9.1f} {med('pve'):8.1f} {med('iou'):6.3f} {med('kp'):6.2f} {med('s'):6.1f}"
            f" {med('cpu'):6.1f}"
            f"   ({mean('mpjpe'):.1f}; {mean('pve'):.1f}; {mean('iou'):.3f}; {mean('kp'):.2f}; {mean('s'):.1f}){extra}"
        )
    print(f"peak RAM {_peak_mb():.0f} MB (whole process incl. Blender)")
    print(
        f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall times include waiting)"
    )
    print(
        "goals (main, 2 cores): PA-MPJPE <= 25 mm, PA-PVE <= 30 mm, IoU >= 0.95, <= 20 s, <= 1.5 GB; "
        "noise3 PA-MPJPE <= 40 mm"
    )
    return 0


if __name__ == "__main__":
    from atlas_addon.bpy_exit import run_and_exit  # bpy 4.2/4.5 cannot exit normally

    run_and_exit(main)
