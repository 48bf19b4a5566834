"""Linear blend skinning (paper eq. 6) in numpy.

``x_i = sum_k w_ik * G_jk @ IB_jk @ x̃_i`` with ``G`` the posed world similarity of a joint and
``IB`` the inverse of its rest (template) world transform. The per-vertex blended 3x4 matrix is
accumulated influence slot by influence slot over only the vertices that use the slot
(:class:`SkinSlots`), which beats a dense (V, J) product for body models where most vertices have
one to three influences.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SkinSlots", "linear_blend_skinning", "skin_matrices"]


class SkinSlots:
    """Precomputed sparse layout of (V, I) influence lists."""

    def __init__(self, indices: np.ndarray, weights: np.ndarray):
        idx = np.asarray(indices, dtype=np.int64)
        w = np.asarray(weights, dtype=np.float32)
        self.num_vertices = idx.shape[0]
        self.first_joint = idx[:, 0].copy()
        self.first_weight = w[:, 0, None].copy()
        self.slots: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for k in range(1, idx.shape[1]):
            rows = np.nonzero(w[:, k] != 0)[0]
            if rows.size:
                self.slots.append((rows, idx[rows, k].copy(), w[rows, k, None].copy()))

    def blend(self, per_joint: np.ndarray) -> np.ndarray:
        """``(J, C)`` float32 rows -> ``(V, C)`` weighted blend per vertex."""
        out = np.take(per_joint, self.first_joint, axis=0)
        out *= self.first_weight
        for rows, joints, w in self.slots:
            tmp = np.take(per_joint, joints, axis=0)
            tmp *= w
            out[rows] += tmp
        return out


def skin_matrices(world: np.ndarray, inverse_bind: np.ndarray) -> np.ndarray:
    """``(J, 4, 4)`` posed world and inverse bind -> ``(J, 3, 4)`` skinning transforms."""
    return (world @ inverse_bind)[:, :3, :]


def linear_blend_skinning(rest: np.ndarray, skin: np.ndarray, slots: SkinSlots) -> np.ndarray:
    """Skin ``rest`` (V, 3) with ``skin`` (J, 3, 4) transforms. Returns float32 (V, 3)."""
    a = np.ascontiguousarray(skin.reshape(skin.shape[0], 12), dtype=np.float32)
    m = slots.blend(a).reshape(-1, 3, 4)
    x = np.asarray(rest, dtype=np.float32)
    return np.einsum("vij,vj->vi", m[:, :, :3], x) + m[:, :, 3]
