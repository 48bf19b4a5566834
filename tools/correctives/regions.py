"""Joint neighbourhoods, body parts, seam rings and geodesic activation masks.

Definitions (documented in docs/correctives.md):

* ``subtree weight`` ``s_v(j) = Σ_{k ∈ subtree(j)} w_vk``: 0 on the parent side of joint j, 1 on the
  child side. LBS errors of a bend at j live where it is strictly between 0 and 1.
* ``seam ring`` of j: the vertices of its segment whose subtree weight is closest to 0.5 (the
  "vertex ring around the joint" of the paper, found from the skin weights, so it works for any
  topology).
* ``part(k)``: vertices whose largest skin weight is joint k. ``seg(j)``: the joint's own and
  adjacent body parts: part(j) ∪ part(parent) ∪ part(same-side children) ∪ the blend zone
  ``0.02 < s_v(j) < 0.98``, without vertices of the other body side (see :func:`joint_region`).
* mask init ``A_j(v) = (1 - d(v, ring_j) / max_seg d) · 1[v ∈ seg(j)]`` with d the mesh-graph
  geodesic distance (Dijkstra over edges inside seg(j)) from the seam ring.
* ``n(j)``: j, its parent and its children (excluding non-feature joints; a centre joint skips its
  lateral children); for joints whose parent is a "hand" joint (several children, e.g.
  metacarpals/thumb on the wrist) also the siblings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from atlas_addon.core.model import Model

from .mesh import Adjacency, geodesic_distance

__all__ = [
    "JointRegion",
    "children_of",
    "default_excluded_joints",
    "dense_skin",
    "joint_region",
    "neighbourhood",
    "side_of_joints",
    "subtree",
    "subtree_weights",
]


def children_of(parents: np.ndarray) -> list[list[int]]:
    ch: list[list[int]] = [[] for _ in range(parents.size)]
    for j, p in enumerate(parents):
        if p >= 0:
            ch[int(p)].append(j)
    return ch


def subtree(parents: np.ndarray, j: int) -> np.ndarray:
    ch = children_of(parents)
    out, stack = [], [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(ch[k])
    return np.array(sorted(out), dtype=np.int64)


def dense_skin(model: Model) -> np.ndarray:
    w = np.zeros((model.num_vertices, model.num_joints))
    np.add.at(
        w,
        (np.repeat(np.arange(model.num_vertices), model.skin_indices.shape[1]), model.skin_indices.reshape(-1)),
        model.skin_weights.reshape(-1).astype(np.float64),
    )
    return w


def subtree_weights(model: Model, dense: np.ndarray, j: int) -> np.ndarray:
    return dense[:, subtree(model.joint_parents, j)].sum(axis=1)


def default_excluded_joints(model: Model) -> list[int]:
    """Joints that get no corrective group and are no feature: the first two (global) joints,
    eyes, and joints without any skin weight in their subtree."""
    names = model.joint_names
    out = {0, 1} if model.num_joints > 2 else {0}
    for j, n in enumerate(names):
        low = n.lower()
        if low.startswith("eye") or "_eye" in low:
            out.add(j)
    return sorted(out)


def side_of_joints(model: Model) -> np.ndarray:
    """+1 left, -1 right, 0 centre per joint (from names ``*_l`` / ``*_r``)."""
    out = np.zeros(model.num_joints, dtype=np.int64)
    for j, n in enumerate(model.joint_names):
        low = n.lower()
        if low.endswith(("_l", ".l")) or "_l_" in low or low.startswith("left"):
            out[j] = 1
        elif low.endswith(("_r", ".r")) or "_r_" in low or low.startswith("right"):
            out[j] = -1
    return out


def neighbourhood(model: Model, j: int, excluded: set[int], sibling_parents: set[int]) -> list[int]:
    """n(j): the joint, its parent and children (and siblings under ``sibling_parents``).

    A centre joint does not take its lateral children (they drive their own groups, which take
    the centre joint as parent input), so no group couples the two body sides."""
    parents = model.joint_parents
    ch = children_of(parents)
    side = side_of_joints(model)
    nb = {j} | {k for k in ch[j] if side[j] != 0 or side[k] == 0}
    p = int(parents[j])
    if p >= 0:
        nb.add(p)
        if p in sibling_parents:
            nb |= set(ch[p])
    return sorted(nb - excluded)


@dataclass
class JointRegion:
    joint: int
    inputs: list[int]  # n(j)
    ring: np.ndarray  # seam ring vertices
    segment: np.ndarray  # bool (V,)
    geodesic: np.ndarray  # (V,) distance from the ring inside the segment (inf outside)
    vertices: np.ndarray  # support (A_init > 0), sorted
    mask_init: np.ndarray  # A_init on ``vertices``


def joint_region(
    model: Model,
    adj: Adjacency,
    rest: np.ndarray,
    dense: np.ndarray,
    j: int,
    inputs: list[int],
    seam_threshold: float = 0.02,
    ring_band: float = 0.2,
    midplane_margin: float = 0.02,
    border_taper: float = 0.03,
) -> JointRegion:
    """Segment, seam ring, geodesic distance and initial mask of joint j.

    ``seg(j)`` = vertices dominated by j, its parent or its same-side children (a centre joint
    only takes its centre children: lateral children have their own groups) plus the blend zone
    ``seam_threshold < s_v(j) < 1 - seam_threshold``. A lateral joint loses the vertices dominated
    by joints of the other side and those more than ``midplane_margin`` across the mid-plane
    (x = 0); a centre joint keeps only vertices dominated by centre joints.

    The initial mask is ``(1 - d_ring / max d_ring)`` times a taper ``min(1, d_border /
    border_taper)`` (geodesic distance to the segment's border), so a trained correction fades out
    before the segment ends instead of stopping at a visible seam.
    """
    parents = model.joint_parents
    ch = children_of(parents)
    side = side_of_joints(model)
    near = [j] + [k for k in ch[j] if side[k] == side[j] or (side[j] != 0 and side[k] == 0)]
    if parents[j] >= 0:
        near.append(int(parents[j]))
    dominant = np.argmax(dense, axis=1)
    s = subtree_weights(model, dense, j)
    seg = np.isin(dominant, near) | ((s > seam_threshold) & (s < 1.0 - seam_threshold))
    if side[j] != 0:  # lateral joint: nothing of the other side, nothing across the mid-plane
        seg &= (side[dominant] != -side[j]) & (side[j] * rest[:, 0] >= -midplane_margin)
    else:  # centre joint: centre parts only (lateral children correct their own junction)
        seg &= side[dominant] == 0
    dev = np.abs(s - 0.5)
    cand = np.nonzero(seg & (dev < ring_band))[0]
    if cand.size < 8:
        idx = np.nonzero(seg)[0]
        cand = idx[np.argsort(dev[idx], kind="stable")[: max(8, min(32, idx.size))]]
    geo = geodesic_distance(rest, adj, cand, allowed=seg)
    finite = np.isfinite(geo)
    dmax = geo[finite].max() if finite.any() else 1.0
    a = np.where(finite, 1.0 - geo / max(dmax, 1e-12), 0.0)
    if border_taper > 0:
        outside_nbr = np.zeros(seg.size, dtype=bool)
        np.logical_or.at(outside_nbr, adj.src, ~seg[adj.nbr])
        border = np.nonzero(seg & outside_nbr)[0]
        if border.size:
            db = geodesic_distance(rest, adj, border, allowed=seg, limit=border_taper)
            a *= np.clip(np.where(np.isfinite(db), db, border_taper) / border_taper, 0.0, 1.0)
    verts = np.nonzero(a > 0)[0]
    return JointRegion(j, inputs, cand, seg, geo, verts, a[verts])
