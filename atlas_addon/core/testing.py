"""A small synthetic, exactly mirror-symmetric humanoid model for unit tests and benchmarks.

It is built from tubes around an 18-joint skeleton and exercises every block of the format
(shape, expressions, skeletal attributes and basis, correctives, keypoints, polygons/UVs, mirror,
prior, presets, end sites, pose limits, a LOD). It is never the default body.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import model_format as fmt
from .frames import aligned_frame, local_from_world
from .model import Model

__all__ = ["TEST_JOINTS", "make_test_model", "mirror_params"]

ANTERIOR = np.array([0.0, -1.0, 0.0])
POSTERIOR = np.array([0.0, 1.0, 0.0])
MIRROR_X = np.array([-1.0, 1.0, 1.0])  # x -> -x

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

    One step per block of the format, in this order (the random stream is drawn by the shape basis, then
    the skeleton basis, then the correctives, so each step's output stays the same for a seed):
    skeleton -> tube mesh -> mirror maps -> skin weights -> shape basis -> expressions -> skeletal attributes
    -> identity blocks (prior, presets, end sites, pose limits) -> keypoints -> LOD -> correctives -> metadata.
    """
    if ring % 4:
        raise ValueError("ring must be a multiple of 4 for exact mirror symmetry")
    rng = np.random.default_rng(seed)
    skel = _skeleton()
    mesh = _tube_mesh(skel, ring, rings_per_tube)
    vmirror = _vertex_mirror(mesh, ring, rings_per_tube)
    jmirror = np.array([skel.index[_mirror_name(n)] for n in skel.names], dtype=np.int32)
    skin_idx, skin_w = _skin_weights(skel, mesh.template, vmirror, jmirror, influences)
    shape_basis = _shape_basis(mesh, num_shape, rng)
    expressions, expr_names = _expressions(mesh, num_expression)
    attributes, attr_meta = _skeletal_attributes(skel, num_skeleton, rng)

    arrays: dict[str, np.ndarray] = {
        "template": mesh.template.astype(np.float32),
        "faces": mesh.triangles,
        "joint_parents": skel.parents,
        "joint_offsets": skel.offsets.astype(np.float64),
        "joint_prerotations": skel.prerotations.astype(np.float64),
        "skin_indices": skin_idx,
        "skin_weights": skin_w,
        "shape_basis": shape_basis.astype(np.float32),
        **attributes,
        "polygon_sizes": np.full(mesh.quads.shape[0], 4, dtype=np.int32),
        "polygon_vertices": mesh.quads.reshape(-1).astype(np.int32),
        "polygon_uvs": mesh.uvs.astype(np.float32),
        "vertex_mirror": vmirror,
        "joint_mirror": jmirror,
        **_identity_blocks(skel, num_skeleton, num_shape),
        **expressions,
        **_keypoints(skel, mesh),
        **_half_lod(mesh),
    }
    if correctives:
        arrays.update(
            _test_correctives(skel.parents, jmirror, skin_idx, skin_w, vmirror, mesh.template, hidden_per_group, rng)
        )
    return Model.from_arrays(arrays, _metadata(skel, attr_meta, expr_names, seed))


# ------------------------------------------------------------------------------------------------ skeleton
@dataclass
class _Skeleton:
    names: list[str]
    index: dict[str, int]
    parents: np.ndarray  # (J,) int32
    positions: np.ndarray  # (J, 3) world rest positions
    sites: dict[str, np.ndarray]  # end-site name -> world position
    bone_targets: np.ndarray  # (J, 3) where each joint's +Y points: its main child or end site
    frames: np.ndarray  # (J, 3, 3) skeleton-aligned rest frames
    offsets: np.ndarray  # (J, 3) in the parent frame
    prerotations: np.ndarray  # (J, 4) xyzw

    def world(self, name: str) -> np.ndarray:
        """World position of a joint or an end site."""
        return self.positions[self.index[name]] if name in self.index else self.sites[name]


def _skeleton() -> _Skeleton:
    """The 18 joints of TEST_JOINTS with skeleton-aligned frames (+Y to the main child or end site)."""
    names = [j[0] for j in TEST_JOINTS]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([-1 if p is None else index[p] for _, p, _, _ in TEST_JOINTS], dtype=np.int32)
    pos = np.array([j[2] for j in TEST_JOINTS], dtype=np.float64)
    sites = {n: np.array(p, dtype=np.float64) for n, _, p in TEST_END_SITES}
    first_child = {int(p): j for j, p in reversed(list(enumerate(parents))) if p >= 0}
    along = {"root": "pelvis", "pelvis": "spine", "chest": "neck"}  # joints with several children
    targets = []
    for j, name in enumerate(names):
        site = next((s for s, par, _ in TEST_END_SITES if par == name), None)
        if name in along:
            targets.append(pos[index[along[name]]])
        elif site is not None:
            targets.append(sites[site])
        else:
            targets.append(pos[first_child[j]])
    frames = np.stack([aligned_frame(targets[j] - pos[j], TEST_JOINTS[j][3]) for j in range(len(names))])
    offsets, prerot = local_from_world(pos, frames, parents)
    return _Skeleton(names, index, parents, pos, sites, np.array(targets), frames, offsets, prerot)


# ------------------------------------------------------------------------------------------------ mesh
@dataclass
class _Mesh:
    template: np.ndarray  # (V, 3) float64
    normals: np.ndarray  # (V, 3) ring directions (unit)
    tube_of: np.ndarray  # (V,) tube index of every vertex
    tube_start: dict[int, int]  # tube -> first vertex
    mirror_tube: dict[int, int]  # tube -> its mirror tube (itself for centre tubes)
    quads: np.ndarray  # (P, 4)
    uvs: np.ndarray  # (4P, 2) per corner
    triangles: np.ndarray  # (2P, 3) int32


def _ring_directions(d: np.ndarray, ring: int, centre: bool) -> np.ndarray:
    """(ring, 3) unit directions around the axis ``d``; a centre tube's ring is exactly x-symmetric."""
    u = np.array([1.0, 0.0, 0.0]) - d * d[0]
    if np.linalg.norm(u) < 1e-6:
        u = np.array([0.0, 1.0, 0.0]) - d * d[1]
    u /= np.linalg.norm(u)
    w = np.cross(d, u)
    ang = 2 * np.pi * np.arange(ring) / ring
    ca, sa = np.cos(ang), np.sin(ang)
    if centre:
        k = np.arange(ring)
        km = (ring // 2 - k) % ring  # mirror partner (theta -> pi - theta)
        neg = (k > ring // 4) & (k < 3 * ring // 4)
        ca = np.where(neg, -ca[km], ca)
        sa = np.where(neg, sa[km], sa)
        ca[ring // 4] = 0.0
        ca[3 * ring // 4] = 0.0
    return ca[:, None] * u[None, :] + sa[:, None] * w[None, :]


def _tube(pa: np.ndarray, pb: np.ndarray, r0: float, r1: float, ring: int, rings: int, centre: bool):
    """Vertices and normals of one tube from ``pa`` to ``pb`` (radius r0 -> r1), ring by ring."""
    d = pb - pa
    d /= np.linalg.norm(d)
    dirs = _ring_directions(d, ring, centre)[None]  # (1, ring, 3)
    s = np.linspace(0.0, 1.0, rings)
    centres = pa[None, :] * (1 - s[:, None]) + pb[None, :] * s[:, None]
    radii = r0 * (1 - s) + r1 * s
    v = (centres[:, None, :] + radii[:, None, None] * dirs).reshape(-1, 3)
    n = np.broadcast_to(dirs, (rings, ring, 3)).reshape(-1, 3)
    if centre:
        v[:, 0] = np.where(np.abs(v[:, 0]) < 1e-12, 0.0, v[:, 0])
    return v, n


def _tube_quads_and_uvs(t: int, ring: int, rings: int, base: int, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """Quads of a tube's grid (flipped on the right side so mirrored faces keep outward winding) and their
    corner UVs in the tube's tile of a 5 x 4 atlas."""
    ii, kk = np.meshgrid(np.arange(rings - 1), np.arange(ring), indexing="ij")
    corners = [ii * ring + kk, ii * ring + (kk + 1) % ring, (ii + 1) * ring + (kk + 1) % ring, (ii + 1) * ring + kk]
    q = np.stack(corners, axis=-1).reshape(-1, 4) + base
    uq = np.stack([kk / ring, ii / (rings - 1)], -1)
    du, dv = 1.0 / ring, 1.0 / (rings - 1)
    quv = np.stack([uq, uq + [du, 0], uq + [du, dv], uq + [0, dv]], axis=2).reshape(-1, 4, 2)
    if flip:
        q, quv = q[:, ::-1], quv[:, ::-1]
    return q, quv.reshape(-1, 2) * 0.2 + [0.2 * (t % 5), 0.2 * (t // 5)]


def _tube_mesh(skel: _Skeleton, ring: int, rings: int) -> _Mesh:
    """Tubes around the bones (TEST_TUBES); every right tube is the exact mirror of its left one (TEST_TUBES
    lists each left tube before its right one) and centre tubes are symmetric in themselves."""
    tube_ids = {(a, b): t for t, (a, b, _, _) in enumerate(TEST_TUBES)}
    mirror_tube = {t: tube_ids[(_mirror_name(a), _mirror_name(b))] for t, (a, b, _, _) in enumerate(TEST_TUBES)}
    verts: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    quads, uvs, tube_of = [], [], []
    tube_start: dict[int, int] = {}
    base = 0
    for t, (a, b, r0, r1) in enumerate(TEST_TUBES):
        right = a.endswith("_r")
        if right:
            v, n = verts[mirror_tube[t]] * MIRROR_X, normals[mirror_tube[t]] * MIRROR_X
        else:
            centre = a in skel.index and not a.endswith("_l")
            v, n = _tube(skel.world(a), skel.world(b), r0, r1, ring, rings, centre)
        q, quv = _tube_quads_and_uvs(t, ring, rings, base, flip=right)
        tube_start[t] = base
        verts.append(v)
        normals.append(n)
        tube_of.append(np.full(v.shape[0], t))
        quads.append(q)
        uvs.append(quv)
        base += v.shape[0]
    quads_all = np.concatenate(quads)
    tris = np.concatenate([quads_all[:, [0, 1, 2]], quads_all[:, [0, 2, 3]]]).astype(np.int32)
    return _Mesh(
        np.concatenate(verts),
        np.concatenate(normals),
        np.concatenate(tube_of),
        tube_start,
        mirror_tube,
        quads_all,
        np.concatenate(uvs),
        tris,
    )


def _vertex_mirror(mesh: _Mesh, ring: int, rings: int) -> np.ndarray:
    """Vertex mirror map, constructively: side tubes map onto their mirror tube, centre rings onto themselves."""
    V = mesh.template.shape[0]
    vmirror = np.empty(V, dtype=np.int32)
    n_tube = ring * rings
    k_mirror = (ring // 2 - np.arange(ring)) % ring
    for t in range(len(TEST_TUBES)):
        start, mstart = mesh.tube_start[t], mesh.tube_start[mesh.mirror_tube[t]]
        if mesh.mirror_tube[t] != t:
            vmirror[start : start + n_tube] = mstart + np.arange(n_tube)
        else:
            local = (np.arange(rings)[:, None] * ring + k_mirror[None, :]).reshape(-1)
            vmirror[start : start + n_tube] = start + local
    assert np.abs(mesh.template[vmirror] * [-1, 1, 1] - mesh.template).max() < 1e-12
    return vmirror


# ------------------------------------------------------------------------------------------------ skinning
def _skin_weights(
    skel: _Skeleton, template: np.ndarray, vmirror: np.ndarray, jmirror: np.ndarray, influences: int
) -> tuple[np.ndarray, np.ndarray]:
    """(indices int32, weights float32) of the ``influences`` strongest joints: a Gaussian of the distance to
    each joint's bone segment, exactly mirror symmetric."""
    seg_a = skel.positions
    seg_b = skel.bone_targets.copy()
    seg_b[0] = seg_a[0] + 1e-3 * (seg_b[0] - seg_a[0])  # root gets (almost) no segment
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
    for v in np.nonzero(vmirror == np.arange(template.shape[0]))[0]:
        present = set(skin_idx[v][skin_w[v] > 0].tolist())
        for k in range(influences):
            if skin_w[v, k] > 0 and int(jmirror[skin_idx[v, k]]) not in present:
                skin_w[v, k] = 0.0
        skin_w[v] /= skin_w[v].sum()
    # exact weight symmetry: right vertices copy their mirror's (left) weights
    right = template[:, 0] < 0
    skin_idx[right] = jmirror[skin_idx[vmirror[right]]]
    skin_w[right] = skin_w[vmirror[right]]
    return skin_idx, skin_w


# ------------------------------------------------------------------------------------------------ blocks
def _shape_basis(mesh: _Mesh, num_shape: int, rng: np.random.Generator) -> np.ndarray:
    """(S, V, 3) smooth symmetric radial displacements (draws 3 numbers per component)."""
    template, basis = mesh.template, np.zeros((num_shape, mesh.template.shape[0], 3))
    for n in range(num_shape):
        fz, fx = rng.uniform(2, 9), rng.uniform(2, 9)
        ph = rng.uniform(0, np.pi)
        amp = 0.01 / (n + 1)
        f = amp * np.sin(fz * template[:, 2] + fx * np.abs(template[:, 0]) + ph)
        basis[n] = f[:, None] * mesh.normals
    return basis


def _head_vertices(mesh: _Mesh) -> np.ndarray:
    head_t = next(t for t, tb in enumerate(TEST_TUBES) if tb[0] == "head")
    return np.nonzero(mesh.tube_of == head_t)[0]


EXPRESSIONS = [  # name, selection on head vertices, constant delta; the smiles mirror each other
    ("jawOpen", lambda x: (x[:, 1] < 0) * (x[:, 2] < 1.72), np.array([0.0, 0.0, -0.02])),
    ("smileLeft", lambda x: (x[:, 0] > 0.01) * (x[:, 1] < 0), np.array([0.01, 0.0, 0.01])),
    ("smileRight", lambda x: (x[:, 0] < -0.01) * (x[:, 1] < 0), np.array([-0.01, 0.0, 0.01])),
]


def _expressions(mesh: _Mesh, num_expression: int) -> tuple[dict[str, np.ndarray], list[str]]:
    """Sparse expression block on the head tube (empty when ``num_expression`` is 0)."""
    head = _head_vertices(mesh)
    hv = mesh.template[head]
    names, verts, deltas = [], [], []
    for name, sel, d in EXPRESSIONS[:num_expression]:
        m = sel(hv).astype(bool)
        names.append(name)
        verts.append(head[m])
        deltas.append(np.broadcast_to(d, (int(m.sum()), 3)))
    if not num_expression:
        return {}, names
    return {
        "expression_offsets": np.concatenate([[0], np.cumsum([v.size for v in verts])]).astype(np.int64),
        "expression_vertices": np.concatenate(verts).astype(np.int32),
        "expression_deltas": np.concatenate(deltas).astype(np.float32),
    }, names


# attributes: (name, kind, joint, group); lengths scale the joint's rest offset, scales its subtree
ATTRIBUTES = [
    ("scale_body", "scale", "root", "body"),
    ("scale_head", "scale", "head", "head"),
    ("scale_hand_l", "scale", "wrist_l", "hands"),
    ("scale_hand_r", "scale", "wrist_r", "hands"),
    ("length_spine", "length", "spine", "spine"),
    ("length_chest", "length", "chest", "spine"),
    ("length_neck", "length", "neck", "neck"),
    ("length_head_offset", "length", "head", "neck"),
] + [
    (f"length_{nm}_{side}", "length", f"{jn}_{side}", grp)
    for side in ("l", "r")
    for nm, jn, grp in [
        ("shoulder_width", "shoulder", "arms"),
        ("upperarm", "elbow", "arms"),
        ("lowerarm", "wrist", "arms"),
        ("hip_width", "hip", "legs"),
        ("upperleg", "knee", "legs"),
        ("lowerleg", "ankle", "legs"),
    ]
]


def _skeletal_attributes(
    skel: _Skeleton, num_skeleton: int, rng: np.random.Generator
) -> tuple[dict[str, np.ndarray], dict[str, list[str]]]:
    """Attribute tables, mirror map and a symmetric skeleton basis (overall size, arm length, leg length, then
    random symmetric components drawing A numbers each), and the attribute metadata."""
    names = [a[0] for a in ATTRIBUTES]
    kinds = [a[1] for a in ATTRIBUTES]
    t_rows = [
        (skel.index[j], i, skel.offsets[skel.index[j]]) for i, (_, k, j, _) in enumerate(ATTRIBUTES) if k == "length"
    ]
    s_rows = [(skel.index[j], i, 1.0) for i, (_, k, j, _) in enumerate(ATTRIBUTES) if k == "scale"]
    A, K = len(names), num_skeleton
    amirror = np.array([names.index(_mirror_name(n)) for n in names], dtype=np.int32)
    basis = np.zeros((K, A))
    if K > 0:
        basis[0, [i for i, k in enumerate(kinds) if k == "length"]] = 0.05
        basis[0, names.index("scale_body")] = 0.03
    for k, part in ((1, "arm"), (2, "leg")):
        if k < K:
            basis[k, [i for i, n in enumerate(names) if part in n]] = 0.06
    for k in range(3, K):
        half = rng.normal(0, 0.03, A)
        basis[k] = 0.5 * (half + half[amirror])
    arrays = {
        "skeleton_mean": np.zeros(A, dtype=np.float32),
        "skeleton_basis": basis.astype(np.float32),
        "attribute_translation_joints": np.array([r[0] for r in t_rows], dtype=np.int32),
        "attribute_translation_attributes": np.array([r[1] for r in t_rows], dtype=np.int32),
        "attribute_translation_vectors": np.array([r[2] for r in t_rows], dtype=np.float32).reshape(-1, 3),
        "attribute_scale_joints": np.array([r[0] for r in s_rows], dtype=np.int32),
        "attribute_scale_attributes": np.array([r[1] for r in s_rows], dtype=np.int32),
        "attribute_scale_weights": np.array([r[2] for r in s_rows], dtype=np.float32),
        "attribute_mirror": amirror,
    }
    meta = {"attribute_names": names, "attribute_kinds": kinds, "attribute_groups": [a[3] for a in ATTRIBUTES]}
    return arrays, meta


def _identity_blocks(skel: _Skeleton, num_skeleton: int, num_shape: int) -> dict[str, np.ndarray]:
    """Standard-normal prior, the presets 'tall' / 'short' (skeleton latent 0 at +-1), end sites, pose limits."""
    K, S, J = num_skeleton, num_shape, len(skel.names)
    end_parents = [skel.index[p] for _, p, _ in TEST_END_SITES]
    return {
        "prior_mean": np.zeros(K + S),
        "prior_covariance": np.eye(K + S),
        "preset_skeleton": np.array([[1.0] + [0.0] * (K - 1), [-1.0] + [0.0] * (K - 1)])[:, :K],
        "preset_shape": np.zeros((2, S)),
        "end_site_parents": np.array(end_parents, dtype=np.int32),
        "end_site_offsets": np.array(
            [skel.frames[j].T @ (np.array(x) - skel.positions[j]) for j, (_, _, x) in zip(end_parents, TEST_END_SITES)]
        ),
        "pose_limit_min": np.full((J, 3), -1.5),
        "pose_limit_max": np.full((J, 3), 1.5),
    }


KEYPOINT_NAMES = ["nose", "wrist_l", "wrist_r", "ankle_l", "ankle_r"]


def _keypoints(skel: _Skeleton, mesh: _Mesh) -> dict[str, np.ndarray]:
    """'nose' = the mean of the 4 most anterior head vertices; the others are joints."""
    head = _head_vertices(mesh)
    front = head[np.argsort(mesh.template[head][:, 1])[:4]]
    V = mesh.template.shape[0]
    rows = [0] * 4 + [1, 2, 3, 4]
    cols = [*list(front)] + [V + skel.index[n] for n in KEYPOINT_NAMES[1:]]
    return {
        "keypoint_indices": np.array([rows, cols], dtype=np.int32),
        "keypoint_weights": np.array([0.25] * 4 + [1.0] * 4, dtype=np.float32),
    }


def _half_lod(mesh: _Mesh) -> dict[str, np.ndarray]:
    """A coarse LOD 'half': every other vertex (barycentric on a single vertex), the triangles among them."""
    V = mesh.template.shape[0]
    keep = np.arange(0, V, 2)
    remap = -np.ones(V, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    tris = mesh.triangles
    faces = remap[tris[np.all(remap[tris] >= 0, axis=1)]].astype(np.int32)
    if faces.size == 0:
        faces = np.zeros((1, 3), dtype=np.int32)
    return {
        fmt.lod_key("half", "faces"): faces,
        fmt.lod_key("half", "vertices"): np.stack([keep, keep, keep], 1).astype(np.int32),
        fmt.lod_key("half", "weights"): np.tile(np.array([1.0, 0.0, 0.0], dtype=np.float32), (keep.size, 1)),
    }


def _metadata(skel: _Skeleton, attr_meta: dict[str, list[str]], expr_names: list[str], seed: int) -> dict:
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
        "joint_names": skel.names,
        **attr_meta,
        "expression_names": expr_names,
        "keypoint_names": KEYPOINT_NAMES,
        "preset_names": ["tall", "short"],
        "end_site_names": [n for n, _, _ in TEST_END_SITES],
        "lod_names": ["half"],
    }
    if not expr_names:
        meta.pop("expression_names")
    return meta


def _test_correctives(parents, jmirror, skin_idx, skin_w, vmirror, template, c, rng) -> dict[str, np.ndarray]:
    """Random but exactly mirror-symmetric per-joint corrective groups.

    A group per non-root joint, fed by the joint, its parent and children (6D features), moving the vertices
    those joints influence. Groups of left and centre joints are random (``c`` hidden units; a centre group
    holds mirrored pairs), right groups mirror their left group.
    """
    J = parents.size
    V = template.shape[0]
    influence = np.zeros((V, J))
    np.add.at(influence, (np.repeat(np.arange(V), skin_idx.shape[1]), skin_idx.reshape(-1)), skin_w.reshape(-1))
    groups: dict[int, tuple[list[tuple[dict[int, np.ndarray], np.ndarray]], np.ndarray]] = {}
    for j in range(1, J):
        inputs = sorted(({j, int(parents[j])} | {k for k in range(J) if parents[k] == j}) - {0})
        mj, centre = int(jmirror[j]), bool(jmirror[j] == j)
        if mj < j and not centre:  # right side: mirror the already built left group
            groups[j] = _mirrored_group(*groups[mj], jmirror, vmirror)
        else:
            verts = np.nonzero(influence[:, inputs].sum(axis=1) > 0.05)[0]
            groups[j] = (_random_units(inputs, verts, influence[verts][:, j], centre, c, jmirror, vmirror, rng), verts)
    return _pack_corrective_groups(groups, J)


def _mirror_unit(w_by_joint: dict[int, np.ndarray], offs: np.ndarray, verts: np.ndarray, jmirror, vmirror):
    """One hidden unit mirrored: inputs to the mirror joints (6D feature signs), offsets to mirror vertices."""
    mw = {int(jmirror[j]): w * FEATURE_MIRROR_SIGNS for j, w in w_by_joint.items()}
    mverts = vmirror[verts]
    order = np.argsort(mverts)
    return mw, (offs * [-1.0, 1.0, 1.0])[order], mverts[order]


def _mirrored_group(units, verts, jmirror, vmirror):
    out = []
    for w_by_joint, offs in units:
        mw, moffs, mverts = _mirror_unit(w_by_joint, offs, verts, jmirror, vmirror)
        out.append((mw, moffs))
    return out, mverts


def _random_units(inputs, verts, falloff, centre, c, jmirror, vmirror, rng):
    """``c`` random hidden units (weights N(0, 1) per input feature, offsets N(0, 4 mm) x the joint's
    influence); a centre group draws half of them and adds each one's mirror image."""
    units = []
    n_units = c if not centre else 2 * max(1, c // 2)
    for _ in range(0, n_units, 2 if centre else 1):
        w_by_joint = {a: rng.normal(0, 1.0, 6) for a in inputs}
        offs = rng.normal(0, 0.004, (verts.size, 3)) * falloff[:, None]
        units.append((w_by_joint, offs))
        if centre:
            mw, moffs, mverts = _mirror_unit(w_by_joint, offs, verts, jmirror, vmirror)
            assert np.array_equal(mverts, verts)
            units.append((mw, moffs))
    return units


def _pack_corrective_groups(groups, J: int) -> dict[str, np.ndarray]:
    """The format's corrective block from {joint: (units, vertices)} (features: every joint but the root)."""
    fpos = {j: j - 1 for j in range(1, J)}  # feature slot of joint j
    rows, cols, vals = [], [], []
    hoff, voff, gverts, gweights, gjoints = [0], [0], [], [], []
    for j in range(1, J):
        units, verts = groups[j]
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
        "corrective_feature_joints": np.arange(1, J).astype(np.int32),
        "corrective_layer1_indices": np.array([rows, cols], dtype=np.int32),
        "corrective_layer1_weights": np.array(vals, dtype=np.float32),
        "corrective_group_hidden_offsets": np.array(hoff, dtype=np.int32),
        "corrective_group_vertex_offsets": np.array(voff, dtype=np.int32),
        "corrective_group_vertices": np.concatenate(gverts).astype(np.int32),
        "corrective_group_weights": np.concatenate(gweights).astype(np.float32),
        "corrective_group_joints": np.array(gjoints, dtype=np.int32),
    }
