"""Forward kinematics with similarity transforms (momentum / ATLAS semantics).

Per joint j with parent p (all in the parent's frame)::

    t_loc(j) = offset(j) + translation(j)        # translation from length attributes
    R_loc(j) = PreRot(j) @ Rz @ Ry @ Rx          # Euler XYZ pose applied after the rest rotation
    s_loc(j) = 2 ** log2_scale(j)                # from scale attributes

    t(j) = t(p) + s(p) * R(p) @ t_loc(j)
    R(j) = R(p) @ R_loc(j)
    s(j) = s(p) * s_loc(j)

Roots (parent -1) hang from the global transform ``[R_g | t_g]`` (unit scale). The world matrix of
a joint is ``[s R | t]``. Joints are processed level by level (parents precede children).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SkeletonState",
    "depth_levels",
    "forward_kinematics",
    "parent_frames",
    "similarity_matrices",
    "subtree_matrix",
]


@dataclass
class SkeletonState:
    """World similarity transform of every joint: ``x_world = s * R @ x_local + t``."""

    translations: np.ndarray  # (J, 3) float64
    rotations: np.ndarray  # (J, 3, 3) float64
    scales: np.ndarray  # (J,) float64

    @property
    def matrices(self) -> np.ndarray:
        """``(J, 4, 4)`` world matrices ``[s R | t]``."""
        return similarity_matrices(self.translations, self.rotations, self.scales)

    @property
    def positions(self) -> np.ndarray:
        return self.translations


def similarity_matrices(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    out = np.zeros((*t.shape[:-1], 4, 4), dtype=np.float64)
    out[..., :3, :3] = r * s[..., None, None]
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def depth_levels(parents: np.ndarray) -> list[np.ndarray]:
    """Group joint indices by depth in the tree (roots first)."""
    parents = np.asarray(parents, dtype=np.int64)
    depth = np.zeros(parents.size, dtype=np.int64)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    return [np.nonzero(depth == d)[0] for d in range(int(depth.max()) + 1 if depth.size else 0)]


def forward_kinematics(
    parents: np.ndarray,
    local_translations: np.ndarray,
    local_rotations: np.ndarray,
    local_scales: np.ndarray,
    global_rotation: np.ndarray | None = None,
    global_translation: np.ndarray | None = None,
    levels: list[np.ndarray] | None = None,
) -> SkeletonState:
    """Accumulate local similarity transforms into world transforms.

    Parameters
    ----------
    parents : (J,) int, -1 for roots, parents precede children
    local_translations : (J, 3) joint origin in the parent frame
    local_rotations : (J, 3, 3) rotation relative to the parent frame
    local_scales : (J,) uniform scale of the joint's local space
    global_rotation, global_translation : (3, 3), (3,) transform of the world above the roots
    levels : optional precomputed :func:`depth_levels`
    """
    parents = np.asarray(parents, dtype=np.int64)
    J = parents.size
    if levels is None:
        levels = depth_levels(parents)
    rg = np.eye(3) if global_rotation is None else np.asarray(global_rotation, dtype=np.float64)
    tg = np.zeros(3) if global_translation is None else np.asarray(global_translation, dtype=np.float64)
    t = np.empty((J, 3), dtype=np.float64)
    r = np.empty((J, 3, 3), dtype=np.float64)
    s = np.empty(J, dtype=np.float64)
    tl = np.asarray(local_translations, dtype=np.float64)
    rl = np.asarray(local_rotations, dtype=np.float64)
    sl = np.asarray(local_scales, dtype=np.float64)
    for lvl in levels:
        p = parents[lvl]
        roots = p < 0
        if roots.all():
            t[lvl] = tl[lvl] @ rg.T + tg
            r[lvl] = rg @ rl[lvl]
            s[lvl] = sl[lvl]
            continue
        pp = np.where(roots, 0, p)
        pr = r[pp]
        pt = t[pp]
        ps = s[pp]
        if roots.any():  # mixed level: substitute the global transform for missing parents
            pr = pr.copy()
            pt = pt.copy()
            ps = ps.copy()
            pr[roots] = rg
            pt[roots] = tg
            ps[roots] = 1.0
        t[lvl] = pt + ps[:, None] * np.einsum("nij,nj->ni", pr, tl[lvl])
        r[lvl] = pr @ rl[lvl]
        s[lvl] = ps * sl[lvl]
    return SkeletonState(t, r, s)


# ---------------------------------------------------------------------- derivative helpers
# Shared by the analytic Jacobians of the forward pass (core.fitting.points). They only read a
# SkeletonState; forward results are unchanged.


def subtree_matrix(parents: np.ndarray) -> np.ndarray:
    """``(J, J)`` float matrix ``D[k, j] = 1`` if joint j is k itself or an ancestor of k.

    A parameter of joint j (its rotation, translation or scale) moves exactly the joints k with
    ``D[k, j] = 1``, so sums over "everything below j" are products with D.
    """
    parents = np.asarray(parents, dtype=np.int64)
    J = parents.size
    d = np.zeros((J, J), dtype=np.float64)
    for k in range(J):  # parents precede children: copy the parent's row, add self
        p = parents[k]
        if p >= 0:
            d[k] = d[p]
        d[k, k] = 1.0
    return d


def parent_frames(
    state: SkeletonState, parents: np.ndarray, global_rotation: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World rotation ``(J, 3, 3)`` and scale ``(J,)`` of each joint's parent (roots: the global
    rotation, unit scale). A local translation δ of joint j moves its subtree by ``s_p R_p δ``."""
    parents = np.asarray(parents, dtype=np.int64)
    rg = np.eye(3) if global_rotation is None else np.asarray(global_rotation, dtype=np.float64)
    has = parents >= 0
    pr = np.empty_like(state.rotations)
    ps = np.empty_like(state.scales)
    pr[has] = state.rotations[parents[has]]
    ps[has] = state.scales[parents[has]]
    pr[~has] = rg
    ps[~has] = 1.0
    return pr, ps
