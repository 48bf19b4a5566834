"""Rotation conventions shared by the whole add-on (numpy only).

* Euler ``XYZ`` means x is applied first: ``R = Rz(z) @ Ry(y) @ Rx(x)``. This is momentum's
  convention and also Blender's ``rotation_mode = 'XYZ'``.
* Quaternions are stored ``(x, y, z, w)`` (momentum / MHR order). Blender's mathutils uses
  ``(w, x, y, z)``; convert at the bridge.
* The 6D feature of a rotation is its first two columns, column by column:
  ``[R00, R10, R20, R01, R11, R21]``.

All functions accept arbitrary leading batch dimensions.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "axis_angle_to_matrix",
    "euler_xyz_axes",
    "euler_xyz_to_matrix",
    "matrix_to_euler_xyz",
    "matrix_to_quat_xyzw",
    "orthonormalize",
    "quat_xyzw_to_matrix",
    "rot6d",
    "rot6d_feature",
]


def euler_xyz_to_matrix(euler: np.ndarray) -> np.ndarray:
    """Euler angles ``(..., 3)`` in radians -> rotation matrices ``(..., 3, 3)`` = Rz·Ry·Rx."""
    e = np.asarray(euler, dtype=np.float64)
    cx, cy, cz = np.cos(e[..., 0]), np.cos(e[..., 1]), np.cos(e[..., 2])
    sx, sy, sz = np.sin(e[..., 0]), np.sin(e[..., 1]), np.sin(e[..., 2])
    out = np.empty((*e.shape[:-1], 3, 3), dtype=np.float64)
    out[..., 0, 0] = cz * cy
    out[..., 0, 1] = cz * sy * sx - sz * cx
    out[..., 0, 2] = cz * sy * cx + sz * sx
    out[..., 1, 0] = sz * cy
    out[..., 1, 1] = sz * sy * sx + cz * cx
    out[..., 1, 2] = sz * sy * cx - cz * sx
    out[..., 2, 0] = -sy
    out[..., 2, 1] = cy * sx
    out[..., 2, 2] = cy * cx
    return out


def euler_xyz_axes(euler: np.ndarray) -> np.ndarray:
    """Rotation axes of the three Euler angles ``(..., 3)`` -> ``(..., 3, 3)`` (row l = axis of angle l).

    For ``R = Rz(z) Ry(y) Rx(x)`` applied in some frame ``B`` (world rotation ``B R``), a change ``dθ_l``
    of angle l rotates everything that hangs below it about the world axis ``B @ axes[l]`` by ``dθ_l``:
    x turns about ``Rz Ry e_x``, y about ``Rz e_y``, z about ``e_z``. This is what the analytic Jacobians
    of the forward pass (``core.fitting``) need; it never changes forward results.
    """
    e = np.asarray(euler, dtype=np.float64)
    cy, cz = np.cos(e[..., 1]), np.cos(e[..., 2])
    sy, sz = np.sin(e[..., 1]), np.sin(e[..., 2])
    out = np.zeros((*e.shape[:-1], 3, 3), dtype=np.float64)
    out[..., 0, 0] = cz * cy  # Rz Ry e_x = first column of Rz Ry
    out[..., 0, 1] = sz * cy
    out[..., 0, 2] = -sy
    out[..., 1, 0] = -sz  # Rz e_y
    out[..., 1, 1] = cz
    out[..., 2, 2] = 1.0  # e_z
    return out


def matrix_to_euler_xyz(mat: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz_to_matrix` (y in [-pi/2, pi/2]); ``(..., 3, 3)`` -> ``(..., 3)``."""
    m = np.asarray(mat, dtype=np.float64)
    sy = np.clip(-m[..., 2, 0], -1.0, 1.0)
    y = np.arcsin(sy)
    cy = np.sqrt(m[..., 0, 0] ** 2 + m[..., 1, 0] ** 2)
    regular = cy > 1e-9
    x = np.where(regular, np.arctan2(m[..., 2, 1], m[..., 2, 2]), np.arctan2(-m[..., 1, 2], m[..., 1, 1]))
    z = np.where(regular, np.arctan2(m[..., 1, 0], m[..., 0, 0]), 0.0)
    return np.stack([x, y, z], axis=-1)


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` stored (x, y, z, w) -> ``(..., 3, 3)``. Input is normalised first."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty((*q.shape[:-1], 3, 3), dtype=np.float64)
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quat_xyzw(mat: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> unit quaternions (x, y, z, w) with w >= 0."""
    m = np.asarray(mat, dtype=np.float64)
    batch = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    out = np.empty((m.shape[0], 4), dtype=np.float64)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    for i in range(m.shape[0]):
        r = m[i]
        if tr[i] > 0:
            s = np.sqrt(tr[i] + 1.0) * 2
            w = 0.25 * s
            x = (r[2, 1] - r[1, 2]) / s
            y = (r[0, 2] - r[2, 0]) / s
            z = (r[1, 0] - r[0, 1]) / s
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
            w = (r[2, 1] - r[1, 2]) / s
            x = 0.25 * s
            y = (r[0, 1] + r[1, 0]) / s
            z = (r[0, 2] + r[2, 0]) / s
        elif r[1, 1] > r[2, 2]:
            s = np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
            w = (r[0, 2] - r[2, 0]) / s
            x = (r[0, 1] + r[1, 0]) / s
            y = 0.25 * s
            z = (r[1, 2] + r[2, 1]) / s
        else:
            s = np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
            w = (r[1, 0] - r[0, 1]) / s
            x = (r[0, 2] + r[2, 0]) / s
            y = (r[1, 2] + r[2, 1]) / s
            z = 0.25 * s
        q = np.array([x, y, z, w])
        if q[3] < 0:
            q = -q
        out[i] = q / np.linalg.norm(q)
    return out.reshape((*batch, 4))


def rot6d(mat: np.ndarray) -> np.ndarray:
    """6D representation ``[R00, R10, R20, R01, R11, R21]`` of ``(..., 3, 3)`` -> ``(..., 6)``."""
    m = np.asarray(mat)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


_ROT6D_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])


def rot6d_feature(euler: np.ndarray) -> np.ndarray:
    """Corrective input feature ``6D(R(theta)) - 6D(I)`` for Euler XYZ angles ``(..., 3)`` -> ``(..., 6)``.

    Computed directly from the Euler angles (only the first two columns of Rz·Ry·Rx are needed).
    """
    e = np.asarray(euler, dtype=np.float64)
    cx, cy, cz = np.cos(e[..., 0]), np.cos(e[..., 1]), np.cos(e[..., 2])
    sx, sy, sz = np.sin(e[..., 0]), np.sin(e[..., 1]), np.sin(e[..., 2])
    out = np.empty((*e.shape[:-1], 6), dtype=np.float64)
    out[..., 0] = cz * cy - 1.0
    out[..., 1] = sz * cy
    out[..., 2] = -sy
    out[..., 3] = cz * sy * sx - sz * cx
    out[..., 4] = sz * sy * sx + cz * cx - 1.0
    out[..., 5] = cy * sx
    return out


def axis_angle_to_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: unit axes ``(..., 3)`` and angles ``(...)`` -> ``(..., 3, 3)``."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    th = np.asarray(angle, dtype=np.float64)[..., None, None]
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=-1).reshape((*a.shape[:-1], 3, 3))
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + np.sin(th) * k + (1 - np.cos(th)) * (k @ k)


def orthonormalize(mat: np.ndarray) -> np.ndarray:
    """Closest rotation (polar decomposition via SVD) of ``(..., 3, 3)`` matrices, det = +1."""
    m = np.asarray(mat, dtype=np.float64)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt
