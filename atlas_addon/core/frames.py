"""Skeleton-aligned joint frames (used by model builders, the rig plan and adapters).

Rule (docs/skeleton.md): a joint frame has **+Y along its bone**, from the joint towards its main
child (or end site), and **+Z towards the joint's flexion direction** (the way the child moves when
the joint flexes), made orthogonal to Y; ``X = Y × Z``. A positive rotation about local X is then
flexion for every hinge (elbow, knee, finger joints), and Blender's bone convention holds (a bone
points along its local +Y).
"""

from __future__ import annotations

import numpy as np

from .rotation import matrix_to_quat_xyzw

__all__ = ["aligned_frame", "aligned_frames", "local_from_world"]


def aligned_frame(direction: np.ndarray, z_hint: np.ndarray) -> np.ndarray:
    """Rotation whose columns are (X, Y, Z) with Y ∥ direction and Z as close as possible to z_hint."""
    y = np.asarray(direction, dtype=np.float64)
    y = y / np.linalg.norm(y)
    z = np.asarray(z_hint, dtype=np.float64)
    z = z - y * (z @ y)
    nz = np.linalg.norm(z)
    if nz < 1e-8:
        raise ValueError("z hint is parallel to the bone direction")
    z = z / nz
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def aligned_frames(heads: np.ndarray, tails: np.ndarray, z_hints: np.ndarray) -> np.ndarray:
    return np.stack([aligned_frame(t - h, z) for h, t, z in zip(heads, tails, z_hints)])


def local_from_world(positions: np.ndarray, frames: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rest positions (J, 3) and frames (J, 3, 3) -> (offsets in parent frame, xyzw prerotations)."""
    parents = np.asarray(parents, dtype=np.int64)
    offsets = np.empty_like(positions, dtype=np.float64)
    local = np.empty_like(frames, dtype=np.float64)
    for j, p in enumerate(parents):
        if p < 0:
            offsets[j] = positions[j]
            local[j] = frames[j]
        else:
            offsets[j] = frames[p].T @ (positions[j] - positions[p])
            local[j] = frames[p].T @ frames[j]
    return offsets, matrix_to_quat_xyzw(local)
