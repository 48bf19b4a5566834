"""Assemble the sample-independent pieces of the default body from the wheel: mesh topology + UVs,
vertex subsets, the joint/end-site regressor, folded skin weights, expressions, keypoints, LODs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import skeleton as sk
from .wheel import BODY_VERTS, EYE_L, EYE_R, TONGUE, Obj, Wheel, mh_to_blender

MODEL_PARTS = (("body", 0, BODY_VERTS), ("tongue", *TONGUE), ("eye_l", *EYE_L), ("eye_r", *EYE_R))
MODEL_FACE_GROUPS = {"body": "body", "helper-tongue": "tongue", "helper-l-eye": "eye_l", "helper-r-eye": "eye_r"}


@dataclass
class Assets:
    obj: Obj
    model_src: np.ndarray  # (V,) base-mesh index of each model vertex
    part_of_vertex: np.ndarray  # (V,) index into MODEL_PARTS
    polygon_sizes: np.ndarray
    polygon_vertices: np.ndarray  # model indices
    polygon_uvs: np.ndarray  # (C, 2)
    faces: np.ndarray  # (F, 3) triangles, model indices
    bank_src: np.ndarray  # model verts then joint-cube verts (base indices)
    vertex_mirror: np.ndarray  # (V,) model indices
    bank_mirror: np.ndarray  # (n_bank,) bank indices
    regressor: np.ndarray  # (K points, n_bank)
    regressor_offset: np.ndarray  # (K, 3) constant term (root sits on the ground)
    rig: dict
    skin_dense: np.ndarray  # (V, 77) float64 folded weights, symmetric, <= 8 per row
    cube_names: list[str]


def joint_cubes(obj: Obj) -> dict[str, np.ndarray]:
    cubes: dict[str, set] = {}
    for fv, g in zip(obj.face_vertices, obj.face_groups):
        if g.startswith("joint-"):
            cubes.setdefault(g, set()).update(fv.tolist())
    return {k: np.array(sorted(v), dtype=np.int64) for k, v in sorted(cubes.items())}


def load_assets(wheel: Wheel) -> Assets:
    obj = wheel.base_obj()
    model_src = np.concatenate([np.arange(a, b) for _, a, b in MODEL_PARTS])
    part_of_vertex = np.concatenate([np.full(b - a, i) for i, (_, a, b) in enumerate(MODEL_PARTS)])
    remap = -np.ones(obj.vertices.shape[0], dtype=np.int64)
    remap[model_src] = np.arange(model_src.size)

    sizes, corners, uvs = [], [], []
    for fv, fu, g in zip(obj.face_vertices, obj.face_uvs, obj.face_groups):
        if g not in MODEL_FACE_GROUPS:
            continue
        r = remap[fv]
        if np.any(r < 0) or np.any(fu < 0):
            raise ValueError(f"face of group {g} leaves the model vertex set or lacks UVs")
        sizes.append(len(fv))
        corners.append(r)
        uvs.append(obj.uvs[fu])
    polygon_sizes = np.array(sizes, dtype=np.int32)
    polygon_vertices = np.concatenate(corners).astype(np.int32)
    polygon_uvs = np.concatenate(uvs).astype(np.float32)
    tris = []
    for c in corners:
        for k in range(1, len(c) - 1):
            tris.append((c[0], c[k], c[k + 1]))
    faces = np.array(tris, dtype=np.int32)

    cubes = joint_cubes(obj)
    cube_src = np.concatenate([cubes[k] for k in cubes])
    bank_src = np.concatenate([model_src, np.unique(cube_src)])
    bank_remap = -np.ones(obj.vertices.shape[0], dtype=np.int64)
    bank_remap[bank_src] = np.arange(bank_src.size)
    mirror = wheel.mirror_pairs()
    bank_mirror = bank_remap[mirror[bank_src]]
    if np.any(bank_mirror < 0):
        raise ValueError("mirror image of a bank vertex is outside the bank")
    vertex_mirror = bank_mirror[: model_src.size]
    if np.any(vertex_mirror >= model_src.size):
        raise ValueError("mirror image of a model vertex is not a model vertex")

    # --- regressor for joints + end sites (linear in the bank vertices, plus a constant)
    kp = wheel.torch_load("anny/data/keypoints/coco.pth")
    K = len(sk.POINT_NAMES)
    R = np.zeros((K, bank_src.size))

    def cube_row(name: str) -> np.ndarray:
        row = np.zeros(bank_src.size)
        row[bank_remap[cubes[name]]] = 1.0 / cubes[name].size
        return row

    def heel_row(side: str) -> np.ndarray:
        wv = np.asarray(kp[("left" if side == "l" else "right") + "_heel"], dtype=np.float64)
        row = np.zeros(bank_src.size)
        nz = np.nonzero(wv)[0]
        if np.any(bank_remap[nz] < 0):
            raise ValueError("heel regressor touches vertices outside the bank")
        row[bank_remap[nz]] = wv[nz] / wv[nz].sum()
        return row

    def location_row(loc: tuple) -> np.ndarray:
        kind = loc[0]
        if kind == "cube":
            return cube_row(loc[1])
        if kind == "lerp":
            _, a, b, t = loc
            return (1 - t) * cube_row(a) + t * cube_row(b)
        if kind == "subtalar":
            s = loc[1]
            return 0.45 * cube_row(f"joint-{s}-ankle") + 0.45 * heel_row(s) + 0.10 * cube_row(f"joint-{s}-foot-1")
        raise ValueError(loc)

    for k, j in enumerate(sk.JOINTS):
        R[k] = location_row(j.location)
    for e, site in enumerate(sk.END_SITES):
        R[len(sk.JOINTS) + e] = location_row(site.location)
    # the root's height is set per body to its lowest sole point (BodyFactory); no constant term
    offset = np.zeros((K, 3))

    # --- skin weights folded onto the 77 joints
    rig = wheel.rig("default")
    bone_to_joint = sk.mh_bone_to_joint(rig)
    wjson = wheel.weights("makehuman")["weights"]
    J = len(sk.JOINTS)
    W = np.zeros((obj.vertices.shape[0], J))
    for bone, pairs in wjson.items():
        if not pairs:
            continue
        arr = np.asarray(pairs, dtype=np.float64)
        np.add.at(W, (arr[:, 0].astype(np.int64), bone_to_joint[bone]), arr[:, 1])
    Wm = W[model_src]
    # the auxiliary eyeballs are rigid: all weight on their eye joint
    for part, joint in (("eye_l", "eye_l"), ("eye_r", "eye_r")):
        rows = part_of_vertex == [p[0] for p in MODEL_PARTS].index(part)
        Wm[rows] = 0.0
        Wm[rows, sk.JOINT_INDEX[joint]] = 1.0
    skin = symmetric_top_k(Wm, mh_to_blender(obj.vertices[model_src]), vertex_mirror, sk.joint_mirror(), 8)
    return Assets(
        obj,
        model_src,
        part_of_vertex,
        polygon_sizes,
        polygon_vertices,
        polygon_uvs,
        faces,
        bank_src,
        vertex_mirror,
        bank_mirror,
        R,
        offset,
        rig,
        skin,
        list(cubes),
    )


def symmetric_top_k(W: np.ndarray, pos: np.ndarray, vmirror: np.ndarray, jmirror: np.ndarray, k: int) -> np.ndarray:
    """Mirror-symmetric weights with at most k influences per vertex, rows normalised (float64).

    Left (x > 0) vertices keep their weights, right vertices copy their mirror's with mirrored joints,
    centre vertices average their weights with the mirrored ones; truncation keeps mirror pairs whole.
    """
    V, J = W.shape
    W = np.clip(W, 0.0, None)
    W = W / W.sum(axis=1, keepdims=True)
    out = np.zeros_like(W)
    left = pos[:, 0] > 1e-9
    centre = vmirror == np.arange(V)
    # left
    out[left] = W[left]
    # centre: symmetrise
    Wc = W[centre]
    out[centre] = 0.5 * (Wc + Wc[:, jmirror])
    pair_key = np.minimum(np.arange(J), jmirror)
    for v in np.nonzero(left | centre)[0]:
        row = out[v]
        nz = np.nonzero(row > 1e-6)[0]
        if nz.size > k or np.any((row > 0) & (row <= 1e-6)):
            order = nz[np.lexsort((pair_key[nz], -row[nz]))]
            keep = list(order[:k])
            if centre[v] and len(order) > k:
                # do not split a mirror pair at the cut
                last = keep[-1]
                if jmirror[last] != last and jmirror[last] not in keep:
                    keep = keep[:-1]
            new = np.zeros(J)
            new[keep] = row[keep]
            out[v] = new
        out[v] /= out[v].sum()
    right = ~(left | centre)
    src = vmirror[right]
    if np.any(~left[src]):
        raise ValueError("a right-side vertex mirrors onto a non-left vertex")
    out[right] = out[src][:, jmirror]  # weight of joint j on the right = weight of its mirror on the left
    return out


def to_influences(dense: np.ndarray, k: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Dense (V, J) -> (indices (V, k) int32, weights (V, k) float32), rows sum to 1 in float32."""
    _V, _J = dense.shape
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1)
    idx = np.where(w > 0, order, 0).astype(np.int32)
    w32 = (w / w.sum(axis=1, keepdims=True)).astype(np.float32)
    # make the float32 row sums 1 to the last bit where possible (fix up the largest weight)
    for _ in range(3):
        err = (np.float32(1.0) - w32.sum(axis=1, dtype=np.float32)).astype(np.float32)
        w32[:, 0] += err
    return idx, w32
