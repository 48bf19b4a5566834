"""All corrective measurements of a model with a trained corrective block (used by the report tool,
the trainer's summary and the docs)."""

from __future__ import annotations

import time

import numpy as np

from atlas_addon.core.model import Model

from .metrics import RegionCache, body_part_of_vertices, evaluate_scenario, locality, region_errors, scenarios
from .pipeline import holdout_poses, strip_correctives
from .reference import ReferenceDeformer, ReferenceSettings
from .training import TrainSettings, build_problem

__all__ = ["compute_metrics", "format_metrics", "settings_from_metadata"]


def settings_from_metadata(model: Model) -> tuple[ReferenceSettings, TrainSettings]:
    info = model.metadata.get("correctives", {})
    ref = ReferenceSettings.from_dict(info.get("reference", {}))
    tr = TrainSettings(**info.get("training", {}))
    return ref, tr


def posed_with(deformer: ReferenceDeformer, model: Model, pose: np.ndarray) -> np.ndarray:
    """LBS of rest + correctives of ``model`` (the engine's evaluator)."""
    return deformer.lbs(pose, rest=deformer.rest + model.correctives.evaluate(pose))


def compute_metrics(model: Model, holdout: np.ndarray | None = None, max_holdout: int | None = None, log=None) -> dict:
    t0 = time.time()
    ref_s, tr_s = settings_from_metadata(model)
    base = Model.from_arrays(strip_correctives(model.arrays), model.metadata)
    deformer = ReferenceDeformer(base, ref_s)
    if holdout is None:
        problem = build_problem(base, deformer, tr_s)
        holdout = holdout_poses(problem, tr_s)
    if max_holdout is not None:
        holdout = holdout[:max_holdout]
    parts = body_part_of_vertices(base)
    errs = {"lbs": [], "corrected": []}
    affected = []
    for pose in holdout:
        ref = deformer.reference(pose)
        lbs = deformer.lbs(pose)
        cor = posed_with(deformer, model, pose)
        errs["lbs"].append(np.linalg.norm(lbs - ref, axis=1))
        errs["corrected"].append(np.linalg.norm(cor - ref, axis=1))
        affected.append(errs["lbs"][-1] > 1e-4)
    e = {k: np.array(v) for k, v in errs.items()}
    regions = region_errors(parts, e, np.array(affected))
    for row in regions.values():
        lb, co = row["lbs"]["mean_mm"], row["corrected"]["mean_mm"]
        row["reduction_pct"] = 100.0 * (1.0 - co / lb) if lb > 0 else 0.0
        lb, co = row["lbs"]["max_mm"], row["corrected"]["max_mm"]
        row["max_reduction_pct"] = 100.0 * (1.0 - co / lb) if lb > 0 else 0.0
    if log:
        log(f"[report] held-out errors on {len(holdout)} poses in {time.time() - t0:.0f}s")
    # scenarios
    cache = RegionCache(base, deformer)
    scen = []
    for sc in scenarios(base, deformer):
        surfaces = {
            "lbs": deformer.lbs(sc.pose),
            "reference": deformer.reference(sc.pose),
            "corrected": posed_with(deformer, model, sc.pose),
        }
        scen.append(
            {
                "name": sc.name,
                "kind": sc.kind,
                "joint": base.joint_names[sc.joint],
                "values": evaluate_scenario(cache, sc, surfaces),
            }
        )
    # locality and sparsity
    loc = [locality(base, model.correctives.evaluate, n) for n in ("elbow_l", "knee_l", "wrist_l", "shoulder_l")]
    loc = [x for x in loc if x]
    net = model.correctives
    groups = []
    rng = np.random.default_rng(0)
    lo = np.asarray(base.arrays.get("pose_limit_min", np.full((base.num_joints, 3), -1.0)))
    hi = np.asarray(base.arrays.get("pose_limit_max", np.full((base.num_joints, 3), 1.0)))
    for g in net.groups:
        j = g.joint
        inside = cache.region(j).segment
        tot = out = 0.0
        for _ in range(8):
            pose = np.zeros((base.num_joints, 3))
            pose[j] = rng.uniform(lo[j], hi[j])
            mag = np.linalg.norm(net.evaluate(pose), axis=1)
            tot += mag.sum()
            out += mag[~inside].sum()
        groups.append(
            {
                "joint": base.joint_names[j],
                "hidden": int(g.w1.shape[0]),
                "vertices": int(g.vertices.size),
                "inputs": [base.joint_names[int(net.feature_joints[i])] for i in g.inputs],
                "outside_fraction": out / tot if tot > 0 else 0.0,
            }
        )
    info = model.metadata.get("correctives", {})
    return {
        "holdout_poses": len(holdout),
        "regions": regions,
        "scenarios": scen,
        "locality": loc,
        "groups": groups,
        "totals": {
            "groups": net.num_groups,
            "hidden": net.num_hidden,
            "group_vertices": int(sum(g.vertices.size for g in net.groups)),
            "distinct_vertices": int(net.active_vertices.size),
            "num_vertices": base.num_vertices,
        },
        "quantisation_max_error_m": info.get("quantisation_max_error_m"),
        "seconds": round(time.time() - t0, 1),
    }


def format_metrics(m: dict) -> str:
    lines = []
    lines.append(f"Held-out poses: {m['holdout_poses']}")
    lines.append("")
    lines.append("Vertex error to the reference (mm): mean over all vertices / mean over affected vertices / max")
    lines.append(
        f"{'region':<8} {'LBS mean':>9} {'+corr':>8} {'LBS aff':>8} {'+corr':>8} {'LBS max':>8} {'+corr':>8} "
        f"{'mean red.':>9} {'max red.':>9}"
    )
    for part, row in m["regions"].items():
        lb, co = row["lbs"], row["corrected"]
        lines.append(
            f"{part:<8} {lb['mean_mm']:9.3f} {co['mean_mm']:8.3f} {lb['mean_affected_mm']:8.3f} "
            f"{co['mean_affected_mm']:8.3f} {lb['max_mm']:8.2f} {co['max_mm']:8.2f} "
            f"{row['reduction_pct']:8.1f}% {row['max_reduction_pct']:8.1f}%"
        )
    lines.append("")
    lines.append("Scenarios (LBS / reference / LBS+correctives)")
    for sc in m["scenarios"]:
        v = sc["values"]
        if sc["kind"] == "volume":
            s = " / ".join(f"{v[k]['volume_change_pct']:+.1f}%" for k in ("lbs", "reference", "corrected"))
            lines.append(f"  {sc['name']:<24} region volume change {s}  (r = {v['lbs']['radius_m'] * 100:.1f} cm)")
        elif sc["kind"] == "twist":
            s = " / ".join(
                f"{v[k]['radius_ratio_mean']:.3f} (min {v[k]['radius_ratio_min']:.3f})"
                for k in ("lbs", "reference", "corrected")
            )
            lines.append(f"  {sc['name']:<24} seam radius ratio {s}")
        else:
            s = " / ".join(
                f"{v[k]['penetrating_vertices']} ({v[k]['penetration_depth_sum_mm']:.0f} mm)"
                for k in ("lbs", "reference", "corrected")
            )
            lines.append(f"  {sc['name']:<24} penetrating vertices (summed depth) {s} of {v['lbs']['query_vertices']}")
    lines.append("")
    lines.append("Locality (max corrective displacement when only this joint bends, every axis ±45/90/135° in limits)")
    for loc in m["locality"]:
        lines.append(
            f"  {loc['joint']:<12} opposite side {loc['max_opposite_side_mm']:.4f} mm "
            f"({loc['opposite_vertices']} verts), head {loc['max_head_mm']:.4f} mm ({loc['head_vertices']} verts)"
        )
    lines.append("")
    t = m["totals"]
    lines.append(
        f"Network: {t['groups']} groups, {t['hidden']} active hidden units, {t['group_vertices']} group "
        f"vertices ({t['distinct_vertices']} distinct of {t['num_vertices']})"
    )
    if m.get("quantisation_max_error_m") is not None:
        lines.append(f"Stored-weight quantisation: max error {m['quantisation_max_error_m'] * 1000:.4f} mm vs float64")
    lines.append(f"{'group':<20} {'hidden':>6} {'verts':>6} {'outside':>8}  inputs")
    for g in m["groups"]:
        lines.append(
            f"{g['joint']:<20} {g['hidden']:6d} {g['vertices']:6d} {100 * g['outside_fraction']:7.2f}%  "
            f"{', '.join(g['inputs'])}"
        )
    return "\n".join(lines)
