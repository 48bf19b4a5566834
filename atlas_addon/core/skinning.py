"""Linear blend skinning (paper eq. 6) in numpy.

``x_i = sum_k w_ik * G_jk @ IB_jk @ x̃_i`` with ``G`` the posed world similarity of a joint and
``IB`` the inverse of its rest (template) world transform. Skin matrices ``A_j = G_j @ IB_j`` are
blended per vertex with a dense ``(V, J)`` weight matrix (one BLAS product), which is the fastest
numpy formulation for the joint counts of body models.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dense_weights", "skin_matrices", "linear_blend_skinning"]

_DENSE_LIMIT = 64_000_000  # V*J above which the sparse gather path is used


def dense_weights(indices: np.ndarray, weights: np.ndarray, num_joints: int) -> np.ndarray | None:
    """``(V, I)`` influence lists -> dense ``(V, J)`` float32 matrix (None if too large)."""
    V = indices.shape[0]
    if V * num_joints > _DENSE_LIMIT:
        return None
    dense = np.zeros((V, num_joints), dtype=np.float32)
    rows = np.repeat(np.arange(V), indices.shape[1])
    np.add.at(dense, (rows, indices.reshape(-1).astype(np.int64)), weights.reshape(-1).astype(np.float32))
    return dense


def skin_matrices(world: np.ndarray, inverse_bind: np.ndarray) -> np.ndarray:
    """``(J, 4, 4)`` posed world and inverse bind -> ``(J, 3, 4)`` skinning transforms."""
    return (world @ inverse_bind)[:, :3, :]


def linear_blend_skinning(
    rest: np.ndarray,
    skin: np.ndarray,
    dense: np.ndarray | None = None,
    indices: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """Skin ``rest`` (V, 3) with ``skin`` (J, 3, 4) transforms. Returns float32 (V, 3)."""
    a = np.ascontiguousarray(skin.reshape(skin.shape[0], 12), dtype=np.float32)
    if dense is not None:
        blended = dense @ a  # (V, 12)
    else:
        assert indices is not None and weights is not None
        blended = np.einsum("vk,vkc->vc", weights.astype(np.float32), a[indices])
    m = blended.reshape(-1, 3, 4)
    x = np.asarray(rest, dtype=np.float32)
    return np.einsum("vij,vj->vi", m[:, :, :3], x) + m[:, :, 3]
