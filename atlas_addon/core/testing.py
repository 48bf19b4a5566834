"""A small synthetic, exactly mirror-symmetric humanoid model for unit tests and benchmarks.

It is built from tubes around an 18-joint skeleton and exercises every block of the format
(shape, expressions, skeletal attributes and basis, correctives, keypoints, polygons/UVs, mirror,
prior, presets, end sites, pose limits, a LOD). It is never the default body.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import model_format as fmt
from .frames import aligned_frame, local_from_world
from .model import Model

__all__ = ["TEST_JOINTS", "make_test_model", "mirror_params"]

ANTERIOR = np.array([0.0, -1.0, 0.0])
POSTERIOR = np.array([0.0, 1.0, 0.0])

# name, parent, position (left side / centre), z hint (flexion direction)
TEST_JOINTS: list[tuple[str, str | None, tuple[float, float, float], np.ndarray]] = [
    ("root", None, (0.0, 0.0, 0.0), ANTERIOR),
    ("pelvis", "root", (0.0, 0.0, 0.95), ANTERIOR),
    ("spine", "pelvis", (0.0, 0.01, 1.15), ANTERIOR),
    ("chest", "spine", (0.0, 0.0, 1.35), ANTERIOR),
    ("neck", "chest", (0.0, 0.0, 1.52), ANTERIOR),
    ("head", "neck", (0.0, -0.01, 1.62), ANTERIOR),
    ("shoulder_l", "chest", (0.18, 0.0, 1.45), ANTERIOR),
    ("elbow_l", "shoulder_l", (0.38, 0.02, 1.24), ANTERIOR),
    ("wrist_l", "elbow_l", (0.56, 0.0, 1.05), ANTERIOR),
    ("shoulder_r", "chest", (-0.18, 0.0, 1.45), ANTERIOR),
    ("elbow_r", "shoulder_r", (-0.38, 0.02, 1.24), ANTERIOR),
    ("wrist_r", "elbow_r", (-0.56, 0.0, 1.05), ANTERIOR),
    ("hip_l", "pelvis", (0.1, 0.0, 0.9), ANTERIOR),
    ("knee_l", "hip_l", (0.11, -0.01, 0.5), POSTERIOR),
    ("ankle_l", "knee_l", (0.11, 0.01, 0.09), ANTERIOR),
    ("hip_r", "pelvis", (-0.1, 0.0, 0.9), ANTERIOR),
    ("knee_r", "hip_r", (-0.11, -0.01, 0.5), POSTERIOR),
    ("ankle_r", "knee_r", (-0.11, 0.01, 0.09), ANTERIOR),
]
# end sites: name, parent, world position
TEST_END_SITES = [
    ("head_end", "head", (0.0, 0.0, 1.84)),
    ("hand_l_end", "wrist_l", (0.66, 0.0, 0.94)),
    ("hand_r_end", "wrist_r", (-0.66, 0.0, 0.94)),
    ("toe_l_end", "ankle_l", (0.11, -0.16, 0.02)),
    ("toe_r_end", "ankle_r", (-0.11, -0.16, 0.02)),
]
# tube segments: (from joint, to joint or end site, radius at start, radius at end)
TEST_TUBES = [
    ("pelvis", "spine", 0.15, 0.14),
    ("spine", "chest", 0.14, 0.15),
    ("chest", "neck", 0.15, 0.07),
    ("neck", "head", 0.06, 0.06),
    ("head", "head_end", 0.09, 0.05),
    ("shoulder_l", "elbow_l", 0.055, 0.045),
    ("elbow_l", "wrist_l", 0.045, 0.035),
    ("wrist_l", "hand_l_end", 0.035, 0.02),
    ("hip_l", "knee_l", 0.08, 0.06),
    ("knee_l", "ankle_l", 0.06, 0.045),
    ("ankle_l", "toe_l_end", 0.045, 0.03),
    ("shoulder_r", "elbow_r", 0.055, 0.045),
    ("elbow_r", "wrist_r", 0.045, 0.035),
    ("wrist_r", "hand_r_end", 0.035, 0.02),
    ("hip_r", "knee_r", 0.08, 0.06),
    ("knee_r", "ankle_r", 0.06, 0.045),
    ("ankle_r", "toe_r_end", 0.045, 0.03),
]


def _mirror_name(name: str) -> str:
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name.endswith("_r"):
        return name[:-2] + "_l"
    if "_l_" in name:
        return name.replace("_l_", "_r_")
    if "_r_" in name:
        return name.replace("_r_", "_l_")
    return name


# sign pattern of the 6D feature under mirroring (R -> D R D, D = diag(-1, 1, 1))
FEATURE_MIRROR_SIGNS = np.array([1.0, -1.0, -1.0, -1.0, 1.0, 1.0])


def mirror_params(model: Model, params: Any) -> Any:
    """Mirror image (x -> -x) of a parameter set on a model with a mirror block.

    Pose Euler (a, b, c) of joint j becomes (a, -b, -c) on its mirror joint (frames are mirrored
    with their X axis flipped), attributes swap with their mirror, global rotation likewise and the
    global translation's x is negated. Shape and expressions are passed through unchanged.
    """
    from .params import Params

    mir = model.mirror()
    if mir is None:
        raise ValueError("model has no mirror block")
    _, jm, am = mir
    p = params.resolved(model)
    pose = p.pose[jm] * np.array([1.0, -1.0, -1.0])
    return Params(
        shape=p.shape,
        expression=p.expression,
        skeleton=p.skeleton,
        skeletal_attributes=p.skeletal_attributes[am],
        pose=pose,
        global_rotation=p.global_rotation * np.array([1.0, -1.0, -1.0]),
        global_translation=p.global_translation * np.array([-1.0, 1.0, 1.0]),
    )


def make_test_model(
    ring: int = 16,
    rings_per_tube: int = 6,
    num_shape: int = 4,
    num_expression: int = 3,
    num_skeleton: int = 3,
    influences: int = 4,
    correctives: bool = True,
    hidden_per_group: int = 4,
    seed: int = 0,
) -> Model:
    """Build the synthetic model. ``ring`` (even) x ``rings_per_tube`` x 17 tubes ~ vertex count.

    The default gives 1,632 vertices; ``ring=48, rings_per_tube=17`` gives ~13.9k, ``ring=96,
    rings_per_tube=61`` gives ~100k (used by benchmarks).
    """
    if ring % 4:
        raise ValueError("ring must be a multiple of 4 for exact mirror symmetry")
    rng = np.random.default_rng(seed)
    names = [j[0] for j in TEST_JOINTS]
    J = len(names)
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([-1 if p is None else index[p] for _, p, _, _ in TEST_JOINTS], dtype=np.int32)
    pos = np.array([j[2] for j in TEST_JOINTS], dtype=np.float64)
    site_pos = {n: np.array(p, dtype=np.float64) for n, _, p in TEST_END_SITES}
    children: dict[int, list[int]] = {i: [] for i in range(J)}
    for j, p in enumerate(parents):
        if p >= 0:
            children[int(p)].append(j)
    main_child_target: list[np.ndarray] = []
    for j, name in enumerate(names):
        site = next((s for s, par, _ in TEST_END_SITES if par == name), None)
        if name == "root":
            main_child_target.append(pos[index["pelvis"]])
        elif name == "pelvis":
            main_child_target.append(pos[index["spine"]])
        elif name == "chest":
            main_child_target.append(pos[index["neck"]])
        elif site is not None:
            main_child_target.append(site_pos[site])
        else:
            main_child_target.append(pos[children[j][0]])
    frames = np.stack([aligned_frame(main_child_target[j] - pos[j], TEST_JOINTS[j][3]) for j in range(J)])
    offsets, prerot = local_from_world(pos, frames, parents)

    # --- mesh: tubes; right-side tubes are exact mirrors of the left ones
    verts: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    tube_of: list[np.ndarray] = []
    polys: list[np.ndarray] = []
    uvs: list[np.ndarray] = []
    base = 0

    def world(name: str) -> np.ndarray:
        return pos[index[name]] if name in index else site_pos[name]

    mirror_tube: dict[int, int] = {}
    tube_ids = {(a, b): t for t, (a, b, _, _) in enumerate(TEST_TUBES)}
    for t, (a, b, _, _) in enumerate(TEST_TUBES):
        mirror_tube[t] = tube_ids[(_mirror_name(a), _mirror_name(b))]
    tube_vertex_start: dict[int, int] = {}
    tube_index: dict[int, int] = {}  # tube -> its position in verts/normals
    for t, (a, b, r0, r1) in enumerate(TEST_TUBES):
        pa, pb = world(a), world(b)
        if a.endswith("_r"):
            # exact mirror of the left tube (TEST_TUBES lists every left tube before its right one)
            src = tube_index[mirror_tube[t]]
            v = verts[src] * np.array([-1.0, 1.0, 1.0])
            nn = normals[src] * np.array([-1.0, 1.0, 1.0])
        else:
            d = pb - pa
            d /= np.linalg.norm(d)
            u = np.array([1.0, 0.0, 0.0]) - d * d[0]
            if np.linalg.norm(u) < 1e-6:
                u = np.array([0.0, 1.0, 0.0]) - d * d[1]
            u /= np.linalg.norm(u)
            w = np.cross(d, u)
            ang = 2 * np.pi * np.arange(ring) / ring
            ca, sa = np.cos(ang), np.sin(ang)
            if a in index and not a.endswith("_l"):  # centre tube: make the ring exactly symmetric
                ks = np.arange(ring)
                km = (ring // 2 - ks) % ring  # mirror partner (theta -> pi - theta)
                neg = (ks > ring // 4) & (ks < 3 * ring // 4)
                ca = np.where(neg, -ca[km], ca)
                sa = np.where(neg, sa[km], sa)
                ca[ring // 4] = 0.0
                ca[3 * ring // 4] = 0.0
            s = np.linspace(0.0, 1.0, rings_per_tube)
            centres = pa[None, :] * (1 - s[:, None]) + pb[None, :] * s[:, None]
            radii = r0 * (1 - s) + r1 * s
            dirs = ca[None, :, None] * u[None, None, :] + sa[None, :, None] * w[None, None, :]
            v = (centres[:, None, :] + radii[:, None, None] * dirs).reshape(-1, 3)
            nn = np.broadcast_to(dirs, (rings_per_tube, ring, 3)).reshape(-1, 3)
            if a in index and not a.endswith("_l"):
                v[:, 0] = np.where(np.abs(v[:, 0]) < 1e-12, 0.0, v[:, 0])
        tube_vertex_start[t] = base
        tube_index[t] = len(verts)
        verts.append(v)
        normals.append(nn)
        tube_of.append(np.full(v.shape[0], t))
        ii, kk = np.meshgrid(np.arange(rings_per_tube - 1), np.arange(ring), indexing="ij")
        q = (
            np.stack(
                [ii * ring + kk, ii * ring + (kk + 1) % ring, (ii + 1) * ring + (kk + 1) % ring, (ii + 1) * ring + kk],
                axis=-1,
            ).reshape(-1, 4)
            + base
        )
        if a.endswith("_r"):
            q = q[:, ::-1]
        polys.append(q)
        uq = np.stack([kk / ring, ii / (rings_per_tube - 1)], -1)
        quv = np.stack(
            [
                uq,
                uq + [1.0 / ring, 0],
                uq + [1.0 / ring, 1.0 / (rings_per_tube - 1)],
                uq + [0, 1.0 / (rings_per_tube - 1)],
            ],
            axis=2,
        ).reshape(-1, 4, 2)
        if a.endswith("_r"):
            quv = quv[:, ::-1]
        uvs.append(quv.reshape(-1, 2) * 0.2 + [0.2 * (t % 5), 0.2 * (t // 5)])
        base += v.shape[0]
    template = np.concatenate(verts)
    normal = np.concatenate(normals)
    V = template.shape[0]
    quads = np.concatenate(polys)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)

    # vertex mirror, constructively: side tubes map onto their mirror tube, centre rings onto themselves
    vmirror = np.empty(V, dtype=np.int32)
    n_tube = ring * rings_per_tube
    k_mirror = (ring // 2 - np.arange(ring)) % ring
    for t in range(len(TEST_TUBES)):
        start, mstart = tube_vertex_start[t], tube_vertex_start[mirror_tube[t]]
        if mirror_tube[t] != t:
            vmirror[start : start + n_tube] = mstart + np.arange(n_tube)
        else:
            local = (np.arange(rings_per_tube)[:, None] * ring + k_mirror[None, :]).reshape(-1)
            vmirror[start : start + n_tube] = start + local
    assert np.abs(template[vmirror] * [-1, 1, 1] - template).max() < 1e-12
    jmirror = np.array([index[_mirror_name(n)] for n in names], dtype=np.int32)

    # --- skin weights: Gaussian of the distance to each joint's bone segment
    seg_a = pos
    seg_b = np.array(main_child_target)
    seg_b[0] = pos[0] + 1e-3 * (seg_b[0] - pos[0])  # root gets (almost) no segment
    ab = seg_b - seg_a
    ap = template[:, None, :] - seg_a[None, :, :]
    tpar = np.clip(np.einsum("vjc,jc->vj", ap, ab) / np.einsum("jc,jc->j", ab, ab)[None], 0.0, 1.0)
    dist = np.linalg.norm(ap - tpar[..., None] * ab[None], axis=-1)
    logits = -((dist / 0.05) ** 2)
    logits[:, 0] = -np.inf
    order = np.argsort(-logits, axis=1, kind="stable")[:, :influences]
    top = np.take_along_axis(logits, order, axis=1)
    wts = np.exp(top - top[:, :1])
    wts[wts < 1e-4] = 0.0
    wts /= wts.sum(axis=1, keepdims=True)
    skin_idx = order.astype(np.int32)
    skin_w = wts.astype(np.float32)
    skin_w /= skin_w.sum(axis=1, keepdims=True)
    # centre vertices: keep only influences whose mirror joint is also present
    for v in np.nonzero(vmirror == np.arange(V))[0]:
        present = set(skin_idx[v][skin_w[v] > 0].tolist())
        for slot in range(influences):
            if skin_w[v, slot] > 0 and int(jmirror[skin_idx[v, slot]]) not in present:
                skin_w[v, slot] = 0.0
        skin_w[v] /= skin_w[v].sum()
    # enforce exact weight symmetry: right vertices copy their mirror's (left) weights
    right = template[:, 0] < 0
    skin_idx[right] = jmirror[skin_idx[vmirror[right]]]
    skin_w[right] = skin_w[vmirror[right]]

    # --- shape basis: smooth symmetric radial displacements
    S = num_shape
    basis = np.zeros((S, V, 3))
    for n in range(S):
        fz, fx = rng.uniform(2, 9), rng.uniform(2, 9)
        ph = rng.uniform(0, np.pi)
        amp = 0.01 / (n + 1)
        f = amp * np.sin(fz * template[:, 2] + fx * np.abs(template[:, 0]) + ph)
        basis[n] = f[:, None] * normal

    # --- expressions on the head tube, sparse; pairs mirror each other
    head_t = next(t for t, tb in enumerate(TEST_TUBES) if tb[0] == "head")
    head_verts = np.nonzero(np.concatenate(tube_of) == head_t)[0]
    hv = template[head_verts]
    expr_names, expr_v, expr_d = [], [], []
    defs = [
        ("jawOpen", lambda x: (x[:, 1] < 0) * (x[:, 2] < 1.72), np.array([0.0, 0.0, -0.02])),
        ("smileLeft", lambda x: (x[:, 0] > 0.01) * (x[:, 1] < 0), np.array([0.01, 0.0, 0.01])),
        ("smileRight", lambda x: (x[:, 0] < -0.01) * (x[:, 1] < 0), np.array([-0.01, 0.0, 0.01])),
    ]
    for name, sel, d in defs[:num_expression]:
        m = sel(hv).astype(bool)
        expr_names.append(name)
        expr_v.append(head_verts[m])
        expr_d.append(np.broadcast_to(d, (int(m.sum()), 3)))
    e_off = np.concatenate([[0], np.cumsum([v.size for v in expr_v])]).astype(np.int64)

    # --- skeletal attributes
    attr_names: list[str] = []
    kinds: list[str] = []
    groups: list[str] = []
    t_rows: list[tuple[int, int, np.ndarray]] = []
    s_rows: list[tuple[int, int, float]] = []

    def add_scale(name: str, joint: str, group: str) -> None:
        attr_names.append(name)
        kinds.append("scale")
        groups.append(group)
        s_rows.append((index[joint], len(attr_names) - 1, 1.0))

    def add_length(name: str, joint: str, group: str) -> None:
        attr_names.append(name)
        kinds.append("length")
        groups.append(group)
        j = index[joint]
        t_rows.append((j, len(attr_names) - 1, offsets[j].copy()))

    add_scale("scale_body", "root", "body")
    add_scale("scale_head", "head", "head")
    add_scale("scale_hand_l", "wrist_l", "hands")
    add_scale("scale_hand_r", "wrist_r", "hands")
    for nm, jn, grp in [
        ("length_spine", "spine", "spine"),
        ("length_chest", "chest", "spine"),
        ("length_neck", "neck", "neck"),
        ("length_head_offset", "head", "neck"),
    ]:
        add_length(nm, jn, grp)
    for side in ("l", "r"):
        for nm, jn, grp in [
            ("shoulder_width", "shoulder", "arms"),
            ("upperarm", "elbow", "arms"),
            ("lowerarm", "wrist", "arms"),
            ("hip_width", "hip", "legs"),
            ("upperleg", "knee", "legs"),
            ("lowerleg", "ankle", "legs"),
        ]:
            add_length(f"length_{nm}_{side}", f"{jn}_{side}", grp)
    A = len(attr_names)
    amirror = np.array([attr_names.index(_mirror_name(n)) for n in attr_names], dtype=np.int32)
    # skeleton basis: overall size, arm length, leg length (symmetric)
    K = num_skeleton
    sk_basis = np.zeros((K, A))
    if K > 0:
        sk_basis[0, [i for i, kind in enumerate(kinds) if kind == "length"]] = 0.05
        sk_basis[0, attr_names.index("scale_body")] = 0.03
    if K > 1:
        for i, attr in enumerate(attr_names):
            if "arm" in attr:
                sk_basis[1, i] = 0.06
    if K > 2:
        for i, attr in enumerate(attr_names):
            if "leg" in attr:
                sk_basis[2, i] = 0.06
    for comp in range(3, K):
        half = rng.normal(0, 0.03, A)
        sk_basis[comp] = 0.5 * (half + half[amirror])

    arrays: dict[str, np.ndarray] = {
        "template": template.astype(np.float32),
        "faces": tris,
        "joint_parents": parents,
        "joint_offsets": offsets.astype(np.float64),
        "joint_prerotations": prerot.astype(np.float64),
        "skin_indices": skin_idx,
        "skin_weights": skin_w,
        "shape_basis": basis.astype(np.float32),
        "skeleton_mean": np.zeros(A, dtype=np.float32),
        "skeleton_basis": sk_basis.astype(np.float32),
        "attribute_translation_joints": np.array([r[0] for r in t_rows], dtype=np.int32),
        "attribute_translation_attributes": np.array([r[1] for r in t_rows], dtype=np.int32),
        "attribute_translation_vectors": np.array([r[2] for r in t_rows], dtype=np.float32).reshape(-1, 3),
        "attribute_scale_joints": np.array([r[0] for r in s_rows], dtype=np.int32),
        "attribute_scale_attributes": np.array([r[1] for r in s_rows], dtype=np.int32),
        "attribute_scale_weights": np.array([r[2] for r in s_rows], dtype=np.float32),
        "polygon_sizes": np.full(quads.shape[0], 4, dtype=np.int32),
        "polygon_vertices": quads.reshape(-1).astype(np.int32),
        "polygon_uvs": np.concatenate(uvs).astype(np.float32),
        "vertex_mirror": vmirror,
        "joint_mirror": jmirror,
        "attribute_mirror": amirror,
        "prior_mean": np.zeros(K + S),
        "prior_covariance": np.eye(K + S),
        "preset_skeleton": np.array([[1.0] + [0.0] * (K - 1), [-1.0] + [0.0] * (K - 1)])[:, :K],
        "preset_shape": np.zeros((2, S)),
        "end_site_parents": np.array([index[p] for _, p, _ in TEST_END_SITES], dtype=np.int32),
        "end_site_offsets": np.array(
            [frames[index[p]].T @ (np.array(x) - pos[index[p]]) for _, p, x in TEST_END_SITES]
        ),
        "pose_limit_min": np.full((J, 3), -1.5),
        "pose_limit_max": np.full((J, 3), 1.5),
    }
    if num_expression:
        arrays["expression_offsets"] = e_off
        arrays["expression_vertices"] = np.concatenate(expr_v).astype(np.int32)
        arrays["expression_deltas"] = np.concatenate(expr_d).astype(np.float32)

    # --- keypoints: two vertex-based (front of head, mirrored pair not needed) + joints
    kp_names = ["nose", "wrist_l", "wrist_r", "ankle_l", "ankle_r"]
    front = head_verts[np.argsort(hv[:, 1])[:4]]
    kp_rows = [0] * 4 + [1, 2, 3, 4]
    kp_cols = [*list(front), V + index["wrist_l"], V + index["wrist_r"], V + index["ankle_l"], V + index["ankle_r"]]
    kp_w = [0.25] * 4 + [1.0] * 4
    arrays["keypoint_indices"] = np.array([kp_rows, kp_cols], dtype=np.int32)
    arrays["keypoint_weights"] = np.array(kp_w, dtype=np.float32)

    # --- a coarse LOD: every other ring vertex (barycentric on a single vertex)
    keep = np.arange(0, V, 2)
    lod_v = np.stack([keep, keep, keep], 1).astype(np.int32)
    lod_w = np.tile(np.array([1.0, 0.0, 0.0], dtype=np.float32), (keep.size, 1))
    remap = -np.ones(V, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    lod_f = remap[tris[np.all(remap[tris] >= 0, axis=1)]].astype(np.int32)
    if lod_f.size == 0:
        lod_f = np.zeros((1, 3), dtype=np.int32)
    arrays[fmt.lod_key("half", "faces")] = lod_f
    arrays[fmt.lod_key("half", "vertices")] = lod_v
    arrays[fmt.lod_key("half", "weights")] = lod_w

    if correctives:
        arrays.update(_test_correctives(parents, jmirror, skin_idx, skin_w, vmirror, template, hidden_per_group, rng))

    meta = {
        "format": fmt.FORMAT_NAME,
        "format_version": fmt.FORMAT_VERSION,
        "name": "atlas-test-humanoid",
        "description": "Synthetic mirror-symmetric tube humanoid for tests (not a body model).",
        "units": "m",
        "axes": {"up": "+Z", "forward": "-Y", "handedness": "right"},
        "license": "GPL-3.0-or-later",
        "provenance": {"generator": "atlas_addon.core.testing.make_test_model", "seed": seed},
        "credits": [],
        "joint_names": names,
        "attribute_names": attr_names,
        "attribute_kinds": kinds,
        "attribute_groups": groups,
        "expression_names": expr_names,
        "keypoint_names": kp_names,
        "preset_names": ["tall", "short"],
        "end_site_names": [n for n, _, _ in TEST_END_SITES],
        "lod_names": ["half"],
    }
    if not num_expression:
        meta.pop("expression_names")
    return Model.from_arrays(arrays, meta)


def _test_correctives(parents, jmirror, skin_idx, skin_w, vmirror, template, c, rng) -> dict[str, np.ndarray]:
    """Random but exactly mirror-symmetric per-joint corrective groups.

    A group per non-root joint, fed by the joint, its parent and children. Groups of left joints
    are random, right groups mirror them; centre groups hold mirrored pairs of hidden units.
    """
    J = parents.size
    feat_joints = np.arange(1, J)  # every joint except the root
    fpos = {int(j): i for i, j in enumerate(feat_joints)}
    nbrs = {j: sorted(({j, int(parents[j])} | {k for k in range(J) if parents[k] == j}) - {0}) for j in range(1, J)}
    rows, cols, vals = [], [], []
    hoff, voff, gverts, gweights, gjoints = [0], [0], [], [], []
    influence = np.zeros((template.shape[0], J))
    np.add.at(
        influence,
        (np.repeat(np.arange(template.shape[0]), skin_idx.shape[1]), skin_idx.reshape(-1)),
        skin_w.reshape(-1),
    )
    signs = np.array([1.0, -1.0, -1.0, -1.0, 1.0, 1.0])
    built: dict[int, tuple[list[tuple[dict[int, np.ndarray], np.ndarray]], np.ndarray]] = {}

    def mirror_unit(w_by_joint: dict[int, np.ndarray], offs: np.ndarray, verts: np.ndarray):
        mw = {int(jmirror[j]): w * signs for j, w in w_by_joint.items()}
        mverts = vmirror[verts]
        order = np.argsort(mverts)
        return mw, (offs * [-1.0, 1.0, 1.0])[order], mverts[order]

    for j in range(1, J):
        inputs = nbrs[j]
        region = np.nonzero(influence[:, nbrs[j]].sum(axis=1) > 0.05)[0]
        is_centre = jmirror[j] == j
        mj = int(jmirror[j])
        if mj < j and not is_centre:  # right side: mirror the already built left group
            units_src, verts_src = built[mj]
            units = []
            for w_by_joint, offs in units_src:
                mw, moffs, mverts = mirror_unit(w_by_joint, offs, verts_src)
                units.append((mw, moffs))
            verts = mverts
        else:
            verts = region
            units = []
            n_units = c if not is_centre else 2 * max(1, c // 2)
            step = 1 if not is_centre else 2
            for _ in range(0, n_units, step):
                w_by_joint = {a: rng.normal(0, 1.0, 6) for a in inputs}
                falloff = influence[verts][:, j][:, None]
                offs = rng.normal(0, 0.004, (verts.size, 3)) * falloff
                units.append((w_by_joint, offs))
                if is_centre:
                    mw, moffs, mverts = mirror_unit(w_by_joint, offs, verts)
                    assert np.array_equal(mverts, verts)
                    units.append((mw, moffs))
            built[j] = (units, verts)
        h0 = hoff[-1]
        for u, (w_by_joint, offs) in enumerate(units):
            for a, w in w_by_joint.items():
                for k in range(6):
                    rows.append(h0 + u)
                    cols.append(fpos[a] * 6 + k)
                    vals.append(w[k])
            gweights.append(offs.reshape(-1))
        hoff.append(h0 + len(units))
        gverts.append(verts)
        voff.append(voff[-1] + verts.size)
        gjoints.append(j)
    return {
        "corrective_feature_joints": feat_joints.astype(np.int32),
        "corrective_layer1_indices": np.array([rows, cols], dtype=np.int32),
        "corrective_layer1_weights": np.array(vals, dtype=np.float32),
        "corrective_group_hidden_offsets": np.array(hoff, dtype=np.int32),
        "corrective_group_vertex_offsets": np.array(voff, dtype=np.int32),
        "corrective_group_vertices": np.concatenate(gverts).astype(np.int32),
        "corrective_group_weights": np.concatenate(gweights).astype(np.float32),
        "corrective_group_joints": np.array(gjoints, dtype=np.int32),
    }
