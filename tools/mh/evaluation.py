"""Measurements of a built default model (used by tools/report_default_model.py and the unit tests).

Held-out bodies come from a random stream that the build never uses (``default_rng([seed, 7])``),
so they are not among the bodies the bases were fitted to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atlas_addon.core import Model, Params

from . import fitting as FT
from . import macros as MC
from . import skeleton as SK

MIRROR_X = np.array([-1.0, 1.0, 1.0])
EVAL_STREAM = 7


def model_rest_skeleton(model: Model) -> FT.RestSkeleton:
    """The closed-form rest skeleton (joints + end sites) of a model, from its own arrays."""
    J, A = model.num_joints, model.num_attributes
    rest = model.rest
    sites = model.end_site_positions(rest)
    P0 = np.concatenate([rest.translations, sites])
    parents = np.concatenate([model.joint_parents, model.end_site_parents])
    S = np.zeros((P0.shape[0], A))
    S[:J] = model.attribute_scale
    T = np.zeros((P0.shape[0], A))
    tr = model.attribute_translation.reshape(J, 3, A)
    for j in range(J):
        for a in np.nonzero(np.abs(tr[j]).sum(axis=0) > 0)[0]:
            if not np.allclose(tr[j, :, a], model.joint_offsets[j], atol=1e-9):
                raise ValueError("length attribute vectors must equal the rest offsets (fractional convention)")
            T[j, a] = 1.0
    return FT.RestSkeleton(P0, parents, S, T)


def evaluation_macros(n: int, seed: int) -> list[MC.Macro]:
    return MC.sample_macros(n, np.random.default_rng([seed, EVAL_STREAM]))


def place_like_model(model: Model, X: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bodies from the BodyFactory have their root at the origin; put it where the model's root is."""
    root = model.rest.translations[0]
    return X + root, P + root


@dataclass
class Reconstruction:
    ks: list[int]
    rms_fit76: np.ndarray  # (len(ks), N) per-body surface RMS (m), 76-attribute skeleton + K shape
    rms_pca16: np.ndarray  # (len(ks), N), 16-component skeleton + K shape
    joint_err_fit76: np.ndarray  # (N, points) vs true
    joint_err_pca16: np.ndarray  # (N, points) vs true
    joint_err_pca16_vs_fit: np.ndarray  # (N, points)
    engine_check_mm: float  # closed form vs Model.forward on a few bodies
    ell: np.ndarray
    beta: np.ndarray


def reconstruct(
    model: Model, X: np.ndarray, P: np.ndarray, ks: list[int], ridge: float = 1e-6, engine_bodies: int = 3
) -> Reconstruction:
    """Held-out reconstruction: fit the skeleton to the true joints, then the shape to the surface."""
    skel = model_rest_skeleton(model)
    W = model.dense_skin_weights.astype(np.float64)
    J = model.num_joints
    basis = model.shape_basis.astype(np.float64)
    ell = skel.fit(P, ridge=ridge)
    kb = model.skeleton_basis.astype(np.float64)
    beta = skel.fit(P, basis=kb, ridge=ridge)
    ell16 = beta @ kb
    out = {}
    for tag, e in (("fit76", ell), ("pca16", ell16)):
        a, b = FT.lbs_rest_coefficients(skel, e, W, J)
        X0 = (X - b) / a[..., None]
        R = X0 - model.template.astype(np.float64)[None]
        rms = np.zeros((len(ks), X.shape[0]))
        for n in range(X.shape[0]):
            w = a[n] ** 2
            for i, k in enumerate(ks):
                if k == 0:
                    res = R[n]
                else:
                    B = basis[:k].reshape(k, -1)
                    Bw = B * np.repeat(w, 3)[None]
                    c = np.linalg.solve(Bw @ B.T, Bw @ R[n].reshape(-1))
                    res = R[n] - (c @ B).reshape(-1, 3)
                rms[i, n] = np.sqrt((w * (res**2).sum(axis=1)).mean())
        out[tag] = rms
    pts76 = skel.points(ell)
    pts16 = skel.points(ell16)
    # closed form == engine (skeleton + surface) on a few bodies
    worst = 0.0
    K = min(model.num_shape, max(ks))
    for n in range(min(engine_bodies, X.shape[0])):
        a, b = FT.lbs_rest_coefficients(skel, ell[n : n + 1], W, J)
        R = (X[n] - b[0]) / a[0][:, None] - model.template
        B = basis[:K].reshape(K, -1)
        Bw = B * np.repeat(a[0] ** 2, 3)[None]
        c = np.linalg.solve(Bw @ B.T, Bw @ R.reshape(-1))
        o = model.forward(Params(shape=c, skeletal_attributes=ell[n]), correctives=False)
        closed = a[0][:, None] * (model.template + (c @ B).reshape(-1, 3)) + b[0]
        worst = max(
            worst, float(np.abs(o.vertices - closed).max()), float(np.abs(o.joint_positions - pts76[n, :J]).max())
        )
    return Reconstruction(
        ks,
        out["fit76"],
        out["pca16"],
        np.linalg.norm(pts76 - P, axis=2),
        np.linalg.norm(pts16 - P, axis=2),
        np.linalg.norm(pts16 - pts76, axis=2),
        worst * 1e3,
        ell,
        beta,
    )


def body_height(vertices: np.ndarray, body_verts: int = 13380) -> float:
    v = vertices[:body_verts]
    return float(v[:, 2].max() - v[:, 2].min())


def measurements(
    vertices: np.ndarray, joints: np.ndarray, sites: np.ndarray, joint_names: list[str], site_names: list[str]
) -> dict[str, float]:
    """Anthropometric measurements of one body in rest pose (joints/end sites as the model defines them)."""
    idx = {n: i for i, n in enumerate(joint_names)}
    sidx = {n: i for i, n in enumerate(site_names)}
    t, v = joints, vertices[:13380]
    h = float(v[:, 2].max() - v[:, 2].min())
    dist = lambda a, b: float(np.linalg.norm(t[idx[a]] - t[idx[b]]))  # noqa: E731
    return {
        "height": h,
        "shoulder_width": dist("shoulder_l", "shoulder_r"),
        "hip_width": dist("hip_l", "hip_r"),
        "arm_ratio": (dist("shoulder_l", "elbow_l") + dist("elbow_l", "wrist_l")) / h,
        "leg_ratio": (dist("hip_l", "knee_l") + dist("knee_l", "talocrural_l")) / h,
        "head_ratio": float(sites[sidx["head_end"], 2] - sites[sidx["jaw_end"], 2]) / h,
        "hand_ratio": float(np.linalg.norm(sites[sidx["middle_end_l"]] - t[idx["wrist_l"]])) / h,
        "foot_ratio": float(np.linalg.norm(sites[sidx["toe_end_l"]] - t[idx["subtalar_l"]])) / h,
        "z_min": float(v[:, 2].min()),
    }


def rest_measurements(model: Model, params_list: list[Params]) -> dict[str, np.ndarray]:
    """Measurements of model bodies in rest pose (engine evaluation)."""
    rows = []
    for p in params_list:
        o = model.forward(p, correctives=False)
        rows.append(
            measurements(
                o.vertices,
                o.joint_positions,
                model.end_site_positions(o.skeleton),
                model.joint_names,
                model.end_site_names,
            )
        )
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


def true_measurements(X: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
    """The same measurements on generated MakeHuman bodies (true joints and end sites)."""
    J = len(SK.JOINT_NAMES)
    rows = [measurements(X[n], P[n, :J], P[n, J:], SK.JOINT_NAMES, SK.END_SITE_NAMES) for n in range(X.shape[0])]
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


# Plausible adult human ranges for the measurements above (joint centres as the model defines them).
# Ratios: segment length / stature around the MakeHuman means, about +-5 population standard deviations
# (anthropometric CVs of 3-5 %). Height: adults including rare very short and very tall people (the issue
# asks the first skeletal component to span ~1.45-2.05 m at +-2 sigma). Neither the prior nor the MakeHuman
# population it was fitted to stays inside them entirely: ~0.3 % of prior samples and ~0.2 % of MakeHuman's own
# held-out bodies leave at least one range (docs/default_model.md); the tests bound that fraction.
HUMAN_RANGES = {
    "height": (1.30, 2.25),  # m
    "shoulder_width": (0.24, 0.52),  # m, between the shoulder joint centres
    "hip_width": (0.15, 0.29),  # m, between the hip joint centres
    "arm_ratio": (0.23, 0.345),  # (upper arm + forearm) / height
    "leg_ratio": (0.42, 0.56),  # (thigh + shin) / height
    "head_ratio": (0.095, 0.15),  # chin to head top / height
    "hand_ratio": (0.085, 0.135),  # wrist to middle fingertip / height
    "foot_ratio": (0.09, 0.15),  # subtalar joint to big-toe tip / height
    "z_min": (-0.02, 0.02),  # m, lowest sole point: feet stay on the ground
}

# Mean and standard deviation of the measurements over 2,000 held-out MakeHuman bodies (the population the
# prior was fitted to; ``evaluation_macros(2000, seed)``, printed by ``tools/report_default_model.py --eval
# 2000``). The prior's samples are compared with these (tests/unit/test_default_model.py). z_min has no
# spread there (every generated body stands exactly on the ground), so it is not in this table.
POPULATION_MOMENTS = {
    "height": (1.7069, 0.1466),
    "shoulder_width": (0.3549, 0.0345),
    "hip_width": (0.2109, 0.0161),
    "arm_ratio": (0.2852, 0.0174),
    "leg_ratio": (0.4853, 0.0180),
    "head_ratio": (0.1217, 0.0074),
    "hand_ratio": (0.1091, 0.0065),
    "foot_ratio": (0.1201, 0.0065),
}


def symmetry_report(model: Model) -> dict[str, float]:
    rest = model.rest
    t = rest.translations
    jm = model.mirror()[1]
    pair = jm != np.arange(model.num_joints)
    R = rest.rotations
    D = np.diag([-1.0, 1.0, 1.0])
    frame_mirror = np.abs(R[jm] - D @ R @ D).max()  # right = M L D with M = D
    orth = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max()
    return {
        "pair_distance_mm": float(np.linalg.norm(t[pair] - t[jm[pair]] * MIRROR_X, axis=1).max() * 1e3),
        "centre_abs_x_mm": float(np.abs(t[~pair, 0]).max() * 1e3),
        "frame_orthonormality": float(orth),
        "frame_det_min": float(np.linalg.det(R).min()),
        "frame_mirror_error": float(frame_mirror),
        "template_mirror_mm": float(np.abs(model.template - model.template[model.mirror()[0]] * MIRROR_X).max() * 1e3),
    }


def body_part_labels(model: Model) -> tuple[np.ndarray, list[str]]:
    """Per-vertex body-part label (for the correctives trainer): the part of the dominant joint."""
    parts = [
        "head",
        "neck",
        "torso",
        "arm_l",
        "arm_r",
        "hand_l",
        "hand_r",
        "leg_l",
        "leg_r",
        "foot_l",
        "foot_r",
        "eye_l",
        "eye_r",
        "tongue",
    ]

    def part_of(name: str) -> str:
        side = name[-1] if name.endswith(("_l", "_r")) else ""
        base = name[:-2] if side else name
        if base in ("head", "jaw"):
            return "head"
        if base == "eye":
            return "eye_" + side
        if base.startswith("neck"):
            return "neck"
        if base in ("root", "pelvis") or base.startswith("spine"):
            return "torso"
        if base in ("clavicle", "scapula", "shoulder", "upperarm_twist", "elbow", "forearm_twist"):
            return "arm_" + side
        if base in ("hip", "thigh_twist", "knee"):
            return "leg_" + side
        if base in ("talocrural", "subtalar", "ball"):
            return "foot_" + side
        return "hand_" + side

    joint_part = np.array([parts.index(part_of(n)) for n in model.joint_names])
    dom = model.skin_indices[np.arange(model.num_vertices), np.argmax(model.skin_weights, axis=1)]
    labels = joint_part[dom]
    vp = model.metadata.get("vertex_parts", {})
    if "tongue" in vp:
        a, b = vp["tongue"]
        labels[a:b] = parts.index("tongue")
    return labels.astype(np.int8), parts
