"""Recover ATLAS local pose rotations from posed joint matrices.

A rig (Blender armature, a retargeted skeleton, …) gives posed joint matrices in its own space.
With rest matrices ``B`` and posed matrices ``P`` (both (J, 4, 4), same space, similarity
transforms), the local pose of joint j with parent p is

    L_j = (B_p⁻¹ B_j)⁻¹ (P_p⁻¹ P_j) = T(loc) · R(θ_j) · s_j

so ``R(θ_j)`` is the rotation part of ``L_j`` with its uniform scale removed. This includes the
effect of constraints/IK (unlike a bone's own rotation channels) and works for any rotation mode.
"""

from __future__ import annotations

import numpy as np

__all__ = ["local_pose_matrices", "local_rotations", "relative_rest"]


def _inv_sim(m: np.ndarray) -> np.ndarray:
    """Inverse of similarity matrices (..., 4, 4) ``[sR | t]``."""
    a = m[..., :3, :3]
    s2 = np.einsum("...ij,...ij->...", a, a) / 3.0  # s^2 (uniform scale)
    inv = np.zeros_like(m)
    at = np.swapaxes(a, -1, -2) / s2[..., None, None]
    inv[..., :3, :3] = at
    inv[..., :3, 3] = -np.einsum("...ij,...j->...i", at, m[..., :3, 3])
    inv[..., 3, 3] = 1.0
    return inv


def relative_rest(rest: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``B_p⁻¹ B_j`` for every joint (roots: ``B_j``). Precompute once per rig."""
    rest = np.asarray(rest, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    out = rest.copy()
    has = parents >= 0
    out[has] = _inv_sim(rest[parents[has]]) @ rest[has]
    return out


def local_pose_matrices(posed: np.ndarray, rest_relative_inv: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``L_j`` (J, 4, 4) from posed matrices and the inverse of :func:`relative_rest`."""
    posed = np.asarray(posed, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    rel = posed.copy()
    has = parents >= 0
    rel[has] = _inv_sim(posed[parents[has]]) @ posed[has]
    return rest_relative_inv @ rel


def local_rotations(
    posed: np.ndarray, rest: np.ndarray, parents: np.ndarray, rest_relative_inv: np.ndarray | None = None
) -> np.ndarray:
    """Local pose rotations ``R(θ_j)`` (J, 3, 3) from posed and rest joint matrices."""
    if rest_relative_inv is None:
        rest_relative_inv = _inv_sim(relative_rest(rest, parents))
    lm = local_pose_matrices(posed, rest_relative_inv, parents)[..., :3, :3]
    scale = np.cbrt(np.linalg.det(lm))
    return lm / scale[..., None, None]
