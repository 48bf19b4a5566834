"""Rotation conventions shared by the whole add-on (numpy only).

* Euler ``XYZ`` means x is applied first: ``R = Rz(z) @ Ry(y) @ Rx(x)``. This is momentum's
  convention and also Blender's ``rotation_mode = 'XYZ'``.
* Quaternions are stored ``(x, y, z, w)`` (momentum / MHR order). Blender's mathutils uses
  ``(w, x, y, z)``; convert at the bridge.
* The 6D feature of a rotation is its first two columns, column by column:
  ``[R00, R10, R20, R01, R11, R21]``.

* :func:`channel_rotations` turns Blender's rotation channels (any ``rotation_mode``: quaternion,
  axis-angle, the six Euler orders) into matrices exactly as Blender does — the one conversion used
  wherever the add-on reads rotations (parameters, live correctives).

All functions accept arbitrary leading batch dimensions.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EULER_ORDERS",
    "ROTATION_MODES",
    "axis_angle_to_matrix",
    "channel_rotations",
    "euler_to_matrix",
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


#: Blender's Euler rotation modes; the letters are the order the axes are applied in ("XYZ": x first)
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
#: every Blender rotation mode of objects and pose bones
ROTATION_MODES = ("QUATERNION", "AXIS_ANGLE", *EULER_ORDERS)


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*np.shape(angle), 3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic, so that every axis turns right-handed
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., j, i] = s
    out[..., i, j] = -s
    return out


def euler_to_matrix(euler: np.ndarray, order: str = "XYZ") -> np.ndarray:
    """Euler angles ``(..., 3)`` (x, y, z in radians, whatever the order) -> ``(..., 3, 3)``, the axes
    applied in ``order`` (Blender's meaning: "ZXY" = z first, then x, then y)."""
    e = np.asarray(euler, dtype=np.float64)
    if order == "XYZ":
        return euler_xyz_to_matrix(e)
    if order not in EULER_ORDERS:
        raise ValueError(f"unknown Euler order {order!r}")
    axes = ["XYZ".index(c) for c in order]
    r = _axis_rotation(axes[0], e[..., axes[0]])
    for a in axes[1:]:
        r = _axis_rotation(a, e[..., a]) @ r
    return r


def channel_rotations(modes, euler: np.ndarray, quaternion_wxyz: np.ndarray, axis_angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(n, 3, 3)`` of n Blender rotation channels, each by its own mode.

    ``modes``: n rotation modes (:data:`ROTATION_MODES`); ``euler`` (n, 3); ``quaternion_wxyz`` (n, 4)
    in Blender's (w, x, y, z) order; ``axis_angle`` (n, 4) as (angle, x, y, z). As Blender computes
    them: quaternions are normalised (an all-zero one becomes (0, 1, 0, 0), 180° about X), axis-angle
    axes are normalised (a zero axis gives the identity). Raises ValueError for an unknown mode.
    """
    modes = np.asarray(modes)
    n = modes.shape[0]
    out = np.empty((n, 3, 3))
    for mode in np.unique(modes):
        idx = np.nonzero(modes == mode)[0]
        if mode == "QUATERNION":
            q = np.asarray(quaternion_wxyz, dtype=np.float64)[idx]
            zero = ~np.any(q != 0.0, axis=1)
            q[zero] = (0.0, 1.0, 0.0, 0.0)
            out[idx] = quat_xyzw_to_matrix(q[:, [1, 2, 3, 0]])
        elif mode == "AXIS_ANGLE":
            aa = np.asarray(axis_angle, dtype=np.float64)[idx]
            axis = aa[:, 1:]
            ok = np.linalg.norm(axis, axis=1) > 1e-35
            rot = np.broadcast_to(np.eye(3), (idx.size, 3, 3)).copy()
            if ok.any():
                rot[ok] = axis_angle_to_matrix(axis[ok], aa[ok, 0])
            out[idx] = rot
        elif mode in EULER_ORDERS:
            out[idx] = euler_to_matrix(np.asarray(euler, dtype=np.float64)[idx], str(mode))
        else:
            raise ValueError(f"unknown rotation mode {mode!r}")
    return out
