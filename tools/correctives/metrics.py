"""Measurements shared by the trainer, the report, the tests and the docs.

* per-region vertex error to the reference (LBS vs LBS + correctives);
* volume of a joint region (patch closed by fans, :func:`mesh.region_volume`) at a bend;
* cross-section radius at a twist seam (candy wrapper);
* self-intersection proxy (:func:`mesh.penetration`) at hip flexion / shoulder raise;
* locality: corrective displacement on the other side / the head when one joint bends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atlas_addon.core.model import Model

from .mesh import boundary_loops, penetration, region_volume, vertex_normals
from .reference import ReferenceDeformer
from .regions import children_of, dense_skin, joint_region, side_of_joints, subtree

__all__ = [
    "Scenario",
    "body_part_of_vertices",
    "evaluate_scenario",
    "locality",
    "region_errors",
    "scenarios",
    "twist_ring",
    "volume_region",
]

PART_KEYWORDS = [
    ("hands", ("thumb", "index", "middle", "ring", "pinky", "finger", "meta", "hand")),
    ("arms", ("clavicle", "scapula", "shoulder", "upperarm", "elbow", "forearm", "wrist", "arm")),
    ("feet", ("talocrural", "subtalar", "ball", "toe", "ankle", "foot")),
    ("legs", ("hip", "thigh", "knee", "leg")),
    ("head", ("neck", "head", "jaw", "eye")),
    ("torso", ("pelvis", "spine", "chest", "root")),
]


def joint_part(name: str) -> str:
    low = name.lower()
    for part, keys in PART_KEYWORDS:
        if any(k in low for k in keys):
            return part
    return "other"


def body_part_of_vertices(model: Model) -> np.ndarray:
    """Body-part label per vertex (from its dominant skin joint)."""
    dom = np.argmax(dense_skin(model), axis=1)
    labels = np.array([joint_part(n) for n in model.joint_names])
    return labels[dom]


@dataclass
class Scenario:
    name: str
    kind: str  # "volume", "twist", "penetration"
    joint: int
    pose: np.ndarray  # (J, 3)
    angle_deg: float


def _first(model: Model, *names: str) -> int | None:
    for n in names:
        if n in model.joint_names:
            return model.joint_index(n)
    return None


def raise_axis(model: Model, deformer: ReferenceDeformer, j: int, angle: float) -> tuple[int, float]:
    """(axis, sign) of the rotation of joint j that lifts its child highest (world +Z)."""
    ch = children_of(model.joint_parents)[j]
    tip = ch[0] if ch else j
    best = (2, 1.0, -np.inf)
    for ax in (0, 2):
        for sg in (1.0, -1.0):
            pose = np.zeros((model.num_joints, 3))
            pose[j, ax] = sg * angle
            z = model.skeleton(deformer.params(pose)).translations[tip, 2]
            if z > best[2]:
                best = (ax, sg, z)
    return best[0], best[1]


def scenarios(model: Model, deformer: ReferenceDeformer) -> list[Scenario]:
    """The fixed measurement poses. Angles are clipped to the model's pose limits (the name
    carries the angle actually used)."""
    J = model.num_joints
    out: list[Scenario] = []
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((J, 3), -np.pi)))
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((J, 3), np.pi)))

    def add(label: str, kind: str, j: int, ax: int, deg: float) -> None:
        a = float(np.clip(np.radians(deg), lo[j, ax], hi[j, ax]))
        if abs(a) < np.radians(5.0):
            return
        p = np.zeros((J, 3))
        p[j, ax] = a
        if any(sc.kind == kind and sc.joint == j and np.array_equal(sc.pose, p) for sc in out):
            return
        out.append(Scenario(f"{label} {abs(np.degrees(a)):.0f}°", kind, j, p, abs(np.degrees(a))))

    for label, names in [
        ("elbow flexion", ("elbow_l",)),
        ("knee flexion", ("knee_l",)),
        ("hip flexion", ("hip_l", "upperleg_l")),
    ]:
        j = _first(model, *names)
        if j is not None:
            for deg in (90.0, 120.0):
                add(label, "volume", j, 0, deg)
    for label, names in [
        ("forearm twist", ("forearm_twist_l",)),
        ("wrist twist", ("wrist_l",)),
        ("upper-arm twist", ("upperarm_twist_l",)),
        ("thigh twist", ("thigh_twist_l",)),
    ]:
        j = _first(model, *names)
        if j is not None:
            add(label, "twist", j, 1, 90.0)
    j = _first(model, "hip_l")
    if j is not None:
        add("hip flexion", "penetration", j, 0, 120.0)
    j = _first(model, "shoulder_l")
    if j is not None:
        ax, sg = raise_axis(model, deformer, j, np.radians(90.0))
        add("shoulder raise", "penetration", j, ax, sg * 90.0)
    return out


class RegionCache:
    """Per-joint regions for the measurements (computed once per model)."""

    def __init__(self, model: Model, deformer: ReferenceDeformer):
        self.model = model
        self.deformer = deformer
        self.dense = dense_skin(model)
        self._regions: dict[int, object] = {}

    def region(self, j: int):
        if j not in self._regions:
            self._regions[j] = joint_region(self.model, self.deformer.adj, self.deformer.rest, self.dense, j, [j])
        return self._regions[j]


def volume_region(cache: RegionCache, j: int) -> tuple[np.ndarray, list[np.ndarray], float]:
    """(faces, boundary loops, radius) of the bend region of joint j.

    The region is the joint's segment within a geodesic radius r of its seam ring, with
    r = 1.5 × the mean distance of the ring to the joint centre, clipped to [2, 12] cm.
    """
    reg = cache.region(j)
    rest = cache.deformer.rest
    centre = cache.model.rest.translations[j]
    r = float(np.clip(1.5 * np.linalg.norm(rest[reg.ring] - centre, axis=1).mean(), 0.02, 0.12))
    sel = reg.segment & (reg.geodesic < r)
    faces = cache.model.faces[np.all(sel[cache.model.faces], axis=1)]
    return faces, boundary_loops(faces), r


def twist_ring(cache: RegionCache, j: int) -> np.ndarray:
    return cache.region(j).ring


def _axis_radius(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = (b - a) / np.linalg.norm(b - a)
    r = x - a
    r = r - np.outer(r @ d, d)
    return np.linalg.norm(r, axis=1)


def evaluate_scenario(cache: RegionCache, sc: Scenario, surfaces: dict[str, np.ndarray]) -> dict[str, dict]:
    """Measure one scenario on several posed surfaces (name -> (V, 3)). Returns name -> numbers."""
    m, d = cache.model, cache.deformer
    out: dict[str, dict] = {}
    if sc.kind == "volume":
        faces, loops, r = volume_region(cache, sc.joint)
        v0 = region_volume(d.rest, faces, loops)
        for k, x in surfaces.items():
            out[k] = {"volume_change_pct": 100.0 * (region_volume(x, faces, loops) / v0 - 1.0), "radius_m": r}
    elif sc.kind == "twist":
        ring = twist_ring(cache, sc.joint)
        p = int(m.joint_parents[sc.joint])
        s0 = m.rest.translations
        st = m.skeleton(d.params(sc.pose)).translations
        r0 = _axis_radius(d.rest[ring], s0[p], s0[sc.joint])
        for k, x in surfaces.items():
            ratio = _axis_radius(x[ring], st[p], st[sc.joint]) / np.maximum(r0, 1e-9)
            out[k] = {
                "radius_ratio_mean": float(ratio.mean()),
                "radius_ratio_min": float(ratio.min()),
                "area_ratio": float((ratio**2).mean()),
            }
    else:
        reg = cache.region(sc.joint)
        par = int(m.joint_parents[sc.joint])
        sel = reg.segment | (cache.region(par).segment if par > 1 else False)
        verts = np.nonzero(sel)[0]
        rest = d.rest[verts]
        exclude = ((rest[:, None, :] - rest[None, :, :]) ** 2).sum(-1) < 0.05**2
        for k, x in surfaces.items():
            nrm = vertex_normals(x, m.faces)
            n, depth = penetration(x, nrm, verts, verts, exclude, radius=0.03)
            out[k] = {
                "penetrating_vertices": n,
                "penetration_depth_sum_mm": 1000.0 * depth,
                "query_vertices": int(verts.size),
            }
    return out


def region_errors(parts: np.ndarray, errors: dict[str, np.ndarray], affected: np.ndarray) -> dict[str, dict]:
    """Per body part mean/max error (mm). ``errors[name]`` is (N, V) in metres; ``affected`` (N, V)
    marks vertices where the reference differs from LBS by more than 0.1 mm."""
    out: dict[str, dict] = {}
    for part in ["all", *sorted(set(parts.tolist()))]:
        sel = np.ones(parts.size, dtype=bool) if part == "all" else parts == part
        row = {}
        for name, e in errors.items():
            ee = e[:, sel]
            aa = affected[:, sel]
            row[name] = {
                "mean_mm": 1000.0 * float(ee.mean()),
                "max_mm": 1000.0 * float(ee.max()),
                "mean_affected_mm": 1000.0 * float(ee[aa].mean()) if aa.any() else 0.0,
            }
        out[part] = row
    return out


def locality(model: Model, evaluate, joint_name: str = "elbow_l", angles_deg=(45.0, 90.0, 135.0)) -> dict:
    """Max corrective displacement on the opposite side and on the head when one joint bends
    (every axis, several angles, within the pose limits when present)."""
    if joint_name not in model.joint_names:
        return {}
    j = model.joint_index(joint_name)
    side = side_of_joints(model)
    dom = np.argmax(dense_skin(model), axis=1)
    if "head" in model.joint_names:  # the head itself (jaw, eyes), not the neck
        head = set(subtree(model.joint_parents, model.joint_index("head")).tolist())
    else:
        head_j = [k for k, n in enumerate(model.joint_names) if joint_part(n) == "head"]
        head = set()
        for k in head_j:
            if model.joint_parents[k] not in head_j:
                head |= set(subtree(model.joint_parents, k).tolist())
    opposite = side[dom] == -side[j] if side[j] != 0 else np.zeros(dom.size, dtype=bool)
    head_mask = np.isin(dom, sorted(head))
    worst_opp, worst_head = 0.0, 0.0
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((model.num_joints, 3), -np.pi)))
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((model.num_joints, 3), np.pi)))
    for ax in range(3):
        for deg in angles_deg:
            for sg in (1.0, -1.0):
                pose = np.zeros((model.num_joints, 3))
                pose[j, ax] = np.clip(sg * np.radians(deg), lo[j, ax], hi[j, ax])
                delta = np.linalg.norm(evaluate(pose), axis=1)
                if opposite.any():
                    worst_opp = max(worst_opp, float(delta[opposite].max()))
                if head_mask.any():
                    worst_head = max(worst_head, float(delta[head_mask].max()))
    return {
        "joint": joint_name,
        "max_opposite_side_mm": 1000.0 * worst_opp,
        "max_head_mm": 1000.0 * worst_head,
        "opposite_vertices": int(opposite.sum()),
        "head_vertices": int(head_mask.sum()),
    }
