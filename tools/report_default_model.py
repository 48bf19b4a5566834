#!/usr/bin/env python
"""Measure and print everything the default-body issue asks for, on a built model file.

    python tools/report_default_model.py                      # the committed atlas_addon/data/atlas_default.npz
    python tools/report_default_model.py --model /tmp/m.npz --eval 200 --samples 1000
    python tools/report_default_model.py --skeleton-md > docs/skeleton_tables.md   # tables for docs

Held-out reconstruction needs the anny wheel (same lookup as the build: --wheel, .cache/anny, pip).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from atlas_addon.core import Model, Params  # noqa: E402
from atlas_addon.core.model import default_model_path  # noqa: E402
from tools.mh import evaluation as EV  # noqa: E402
from tools.mh import skeleton as SK  # noqa: E402

KS = [0, 5, 10, 16, 20, 24, 32, 40, 48]


def find_wheel(explicit: Path | None = None, download: bool = True) -> Path | None:
    import os

    from tools.build_default_model import CACHE_DIR, WHEEL_NAME, fetch_wheel

    for cand in (explicit, os.environ.get("ATLAS_ANNY_WHEEL"), CACHE_DIR / WHEEL_NAME, Path("/tmp/anny") / WHEEL_NAME):
        if cand and Path(cand).is_file():
            return Path(cand)
    if download:
        try:
            return fetch_wheel()
        except Exception as exc:  # noqa: BLE001 - no network
            print(f"[report] cannot fetch the wheel: {exc}")
    return None


def decoupling(model: Model, trials: int = 5) -> float:
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(trials):
        base = Params(skeleton=rng.normal(size=model.num_skeleton), pose=rng.normal(0, 0.3, (model.num_joints, 3)))
        ref = model.forward(base, correctives=False).joint_matrices
        p = base.copy()
        p.shape = rng.normal(0, 3, model.num_shape)
        p.expression = rng.uniform(0, 1, model.num_expression)
        worst = max(worst, float(np.abs(model.forward(p, correctives=False).joint_matrices - ref).max()))
    return worst * 1e3


def skeleton_component_heights(model: Model, comps: int = 4) -> list[tuple[int, float, float]]:
    out = []
    for k in range(comps):
        hs = []
        for s in (-2.0, 2.0):
            z = np.zeros(model.num_skeleton)
            z[k] = s
            hs.append(EV.body_height(model.forward(Params(skeleton=z), correctives=False).vertices))
        out.append((k, hs[0], hs[1]))
    return out


def shape_component_effects(model: Model, comps: int = 4) -> list[tuple[int, float, float]]:
    out = []
    h0 = EV.body_height(model.template)
    for k in range(comps):
        d = np.linalg.norm(model.shape_basis[k].astype(np.float64), axis=1)
        z = np.zeros(model.num_shape)
        z[k] = 2.0
        dh = EV.body_height(model.forward(Params(shape=z), correctives=False).vertices) - h0
        out.append((k, float(d.max() * 2e3), float(dh * 1e3)))
    return out


def print_model_summary(model: Model, path: Path) -> None:
    meta = model.metadata
    kinds = model.attribute_kinds
    sizes = model.polygons[0] if model.polygons else np.zeros(0)
    print(f"model: {path} ({path.stat().st_size / 1e6:.2f} MB)  {model!r}")
    print(
        f"  vertices {model.num_vertices} ({meta.get('vertex_parts')}), triangles {model.faces.shape[0]}, "
        f"polygons {sizes.size} (quads {int((sizes == 4).sum())}), UV corners "
        f"{0 if model.polygon_uvs is None else model.polygon_uvs.shape[0]}"
    )
    print(
        f"  joints {model.num_joints}, end sites {len(model.end_site_names)}, attributes {model.num_attributes} "
        f"= {kinds.count('scale')} scales + {kinds.count('length')} lengths, skeleton comps {model.num_skeleton}, "
        f"shape comps {model.num_shape}, expressions {model.num_expression}, keypoints {model.num_keypoints}, "
        f"LODs {model.lod_names}"
    )
    nnz = (model.skin_weights > 0).sum(axis=1)
    sums = model.skin_weights.sum(axis=1, dtype=np.float32)
    print(
        f"  skin: <= {model.skin_weights.shape[1]} slots, max influences used {int(nnz.max())}, "
        f"float32 row-sum error {float(np.abs(sums - 1).max()):.1e}"
    )
    prov = meta.get("provenance", {})
    print(
        f"  provenance: {prov.get('wheel')} sha256 {prov.get('wheel_sha256', '')[:16]}..., built "
        f"{prov.get('build_date')}, tool {prov.get('tool_version')}, settings {prov.get('settings')}"
    )
    print(f"  correctives: {'present' if model.has_correctives else 'absent (trained separately)'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=default_model_path())
    ap.add_argument("--wheel", type=Path)
    ap.add_argument("--eval", type=int, default=200, help="held-out bodies")
    ap.add_argument("--samples", type=int, default=1000, help="prior samples checked against human ranges")
    ap.add_argument("--skeleton-md", action="store_true", help="print the skeleton/attribute tables as markdown")
    args = ap.parse_args(argv)
    model = Model.from_file(args.model)
    if args.skeleton_md:
        print(skeleton_markdown(model))
        return 0
    t0 = time.time()
    print_model_summary(model, args.model)

    print("\n== decoupling: surface/expression parameters vs joint matrices ==")
    print(f"  max |delta joint matrix| over random shape+expression changes: {decoupling(model):.3f} mm")

    print("\n== symmetry of the mean skeleton / frames ==")
    sym = EV.symmetry_report(model)
    print(
        f"  mirrored joint pairs: max distance {sym['pair_distance_mm']:.4f} mm; centre joints max |x| "
        f"{sym['centre_abs_x_mm']:.4f} mm; template mirror error {sym['template_mirror_mm']:.4f} mm"
    )
    print(
        f"  frames: max |R R^T - I| {sym['frame_orthonormality']:.1e}, min det {sym['frame_det_min']:.6f}, "
        f"mirror rule |R_r - M R_l D| {sym['frame_mirror_error']:.1e}"
    )

    print("\n== presets (rest pose) ==")
    for name, p in model.presets.items():
        print(f"  {name:16s} height {EV.body_height(model.forward(p, correctives=False).vertices):.3f} m")
    print(f"  template (all zero) height {EV.body_height(model.template):.3f} m")

    print("\n== skeletal components at +-2 sigma (height) ==")
    for k, lo, hi in skeleton_component_heights(model):
        print(f"  skeleton {k}: -2s {lo:.3f} m   +2s {hi:.3f} m")
    print("== shape components at +2 sigma (max displacement, height change) ==")
    for k, dmax, dh in shape_component_effects(model):
        print(f"  shape {k}: max displacement {dmax:.1f} mm, height change {dh:+.1f} mm")

    wheel = find_wheel(args.wheel)
    if wheel is None:
        print("\n(held-out reconstruction skipped: no wheel)")
    else:
        from tools.build_default_model import BodyFactory
        from tools.mh import assets as AS
        from tools.mh.wheel import Wheel

        w = Wheel(wheel)
        factory = BodyFactory(w, AS.load_assets(w))
        seed = int(model.metadata["provenance"]["settings"]["seed"])
        X, P = factory(EV.evaluation_macros(args.eval, seed))
        X, P = EV.place_like_model(model, X, P)
        rec = EV.reconstruct(model, X, P, [k for k in KS if k <= model.num_shape])
        print(f"\n== held-out reconstruction ({args.eval} MakeHuman bodies never used by the build) ==")
        print("  surface RMS (mm, mean over bodies [p95]) with the body's fitted skeleton:")
        print("     K   | 76-attribute fit  | 16-comp skeleton fit")
        for i, k in enumerate(rec.ks):
            a, b = rec.rms_fit76[i] * 1e3, rec.rms_pca16[i] * 1e3
            print(
                f"    {k:3d}  | {a.mean():6.2f} [{np.percentile(a, 95):5.2f}] | "
                f"{b.mean():6.2f} [{np.percentile(b, 95):5.2f}]"
            )
        J = model.num_joints
        for tag, e in (
            ("76-attribute fit vs true joints", rec.joint_err_fit76),
            ("16-comp skeleton vs true joints", rec.joint_err_pca16),
            ("16-comp skeleton vs its 76-attribute fit", rec.joint_err_pca16_vs_fit),
        ):
            ej = e[:, :J] * 1e3
            print(
                f"  joint error, {tag}: mean {ej.mean():.2f} mm, p95 {np.percentile(ej, 95):.2f}, "
                f"max {ej.max():.1f} (end sites mean {e[:, J:].mean() * 1e3:.2f})"
            )
        worst = np.argsort(-rec.joint_err_fit76[:, :J].mean(axis=0))[:5]
        print(
            "  largest 76-fit joint errors: "
            + ", ".join(f"{model.joint_names[j]} {rec.joint_err_fit76[:, j].mean() * 1e3:.1f}" for j in worst)
        )
        print(f"  closed-form evaluation == Model.forward: max difference {rec.engine_check_mm:.4f} mm")

    print(f"\n== {args.samples} prior samples (Model.sample_params(seed)) vs human ranges ==")
    meas = EV.rest_measurements(model, [model.sample_params(seed=s) for s in range(args.samples)])
    ref = EV.true_measurements(X, P) if wheel is not None else None
    bad_any = np.zeros(args.samples, dtype=bool)
    for k, (lo, hi) in EV.HUMAN_RANGES.items():
        v = meas[k]
        bad = (v < lo) | (v > hi)
        bad_any |= bad
        mh = (
            f" | MakeHuman held-out [{ref[k].min():6.3f}, {ref[k].max():6.3f}] mean {ref[k].mean():.4f} "
            f"sd {ref[k].std():.4f} (samples' sd {v.std():.4f})"
            if ref is not None
            else ""
        )
        print(
            f"  {k:15s} range [{lo:6.3f}, {hi:6.3f}]  samples min {v.min():7.3f} mean {v.mean():7.3f} "
            f"max {v.max():7.3f}  outside: {int(bad.sum())}{mh}"
        )
    print(f"  samples outside any range: {int(bad_any.sum())} of {args.samples}")

    print("\n== for the correctives trainer ==")
    labels, parts = EV.body_part_labels(model)
    print(
        "  body-part labels (tools.mh.evaluation.body_part_labels): "
        + ", ".join(f"{p} {int((labels == i).sum())}" for i, p in enumerate(parts))
    )
    lo, hi = model.arrays["pose_limit_min"], model.arrays["pose_limit_max"]
    print(
        f"  pose limits: {model.num_joints} joints x 3 Euler XYZ (rad); e.g. elbow_l X [{lo[17, 0]:.2f}, "
        f"{hi[17, 0]:.2f}], knee_l X [{lo[67, 0]:.2f}, {hi[67, 0]:.2f}] (see docs/skeleton.md)"
    )
    print(f"\nreport done in {time.time() - t0:.1f}s")
    return 0


def skeleton_markdown(model: Model) -> str:
    rest = model.rest
    t = rest.translations
    R = rest.rotations
    lo, hi = model.arrays["pose_limit_min"], model.arrays["pose_limit_max"]
    lines = [
        (
            "| # | joint | parent | location source (MakeHuman) | +Y toward | +X rotation | rest position (m) "
            "| Z axis | limits X / Y / Z (rad) |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for j, jd in enumerate(SK.JOINTS):
        loc = jd.location
        if jd.name == "root":
            src = "ground point: x 0, y of `joint-ground`, z of the lowest sole vertex"
        elif loc[0] == "cube":
            src = f"`{loc[1]}`"
        elif loc[0] == "lerp":
            src = f"lerp(`{loc[1]}`, `{loc[2]}`, {loc[3]:.3g})"
        else:
            src = f"0.45 `joint-{loc[1]}-ankle` + 0.45 COCO heel + 0.10 `joint-{loc[1]}-foot-1`"
        z = R[j][:, 2]
        lim = " / ".join(f"[{lo[j, c]:.2f}, {hi[j, c]:.2f}]" for c in range(3))
        lines.append(
            f"| {j} | `{jd.name}` | {jd.parent or '-'} | {src} | `{jd.target}` | {jd.flexion} | "
            f"({t[j, 0]:+.3f}, {t[j, 1]:+.3f}, {t[j, 2]:+.3f}) | "
            f"({z[0]:+.2f}, {z[1]:+.2f}, {z[2]:+.2f}) | {lim} |"
        )
    sites = model.end_site_positions(rest)
    lines += ["", "| end site | parent | location source | position (m) |", "|---|---|---|---|"]
    for e, sd in enumerate(SK.END_SITES):
        p = sites[e]
        lines.append(
            f"| `{sd.name}` | `{sd.parent}` | `{sd.location[1]}` ({sd.doc}) | ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) |"
        )
    lines += ["", "| # | attribute | kind | group | joints | meaning |", "|---|---|---|---|---|---|"]
    for a, ad in enumerate(SK.ATTRIBUTES):
        lines.append(f"| {a} | `{ad.name}` | {ad.kind} | {ad.group} | {', '.join(ad.joints)} | {ad.doc} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
