"""Armature and parameter bulk data via foreach_get/foreach_set.

Pose bones are addressed by joint index through :func:`bone_order` (Blender's pose-bone order
follows its bone tree, not necessarily the model's joint order).
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = [
    "bone_order",
    "read_armature_pose",
    "read_pose_matrices",
    "read_pose_rotations",
    "read_rest_matrices",
    "read_rotation_channels",
    "read_values",
    "set_rotation_mode",
    "write_pose_rotations",
    "write_values",
]


def bone_order(armature: bpy.types.Object, joint_names) -> np.ndarray:
    """``perm`` with ``pose.bones[k]`` = joint ``perm[k]``. Raises KeyError for unknown bones."""
    index = {n: i for i, n in enumerate(joint_names)}
    return np.array([index[pb.name] for pb in armature.pose.bones], dtype=np.int64)


def write_pose_rotations(armature: bpy.types.Object, pose: np.ndarray, order: np.ndarray) -> None:
    """Euler XYZ (J, 3) onto the pose bones (``rotation_euler``); the caller tags the object."""
    pose = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
    armature.pose.bones.foreach_set("rotation_euler", np.ascontiguousarray(pose[order], dtype=np.float32).reshape(-1))


def read_pose_rotations(armature: bpy.types.Object, order: np.ndarray) -> np.ndarray:
    n = len(armature.pose.bones)
    buf = np.empty(n * 3, dtype=np.float32)
    armature.pose.bones.foreach_get("rotation_euler", buf)
    out = np.zeros((n, 3))
    out[order] = buf.reshape(-1, 3)
    return out


def read_rotation_channels(armature) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pose bones' rotation channels in bone order, float64: Euler (n, 3), quaternion WXYZ
    (n, 4), axis-angle (angle, x, y, z) (n, 4). Each bone's rotation mode says which one counts."""
    pbs = armature.pose.bones
    n = len(pbs)
    eul = np.empty(n * 3, dtype=np.float32)
    quat = np.empty(n * 4, dtype=np.float32)
    aa = np.empty(n * 4, dtype=np.float32)
    pbs.foreach_get("rotation_euler", eul)
    pbs.foreach_get("rotation_quaternion", quat)
    pbs.foreach_get("rotation_axis_angle", aa)
    return (
        eul.reshape(n, 3).astype(np.float64),
        quat.reshape(n, 4).astype(np.float64),
        aa.reshape(n, 4).astype(np.float64),
    )


def set_rotation_mode(armature: bpy.types.Object, mode: str = "XYZ") -> None:
    for pb in armature.pose.bones:  # enum: no foreach access
        pb.rotation_mode = mode


def read_pose_matrices(armature_eval: bpy.types.Object, order: np.ndarray, world: bool = True) -> np.ndarray:
    """(J, 4, 4) pose-bone matrices of an *evaluated* armature, in joint order; world space
    (``matrix_world @ pose_bone.matrix``) by default."""
    n = len(armature_eval.pose.bones)
    buf = np.empty(n * 16, dtype=np.float32)
    armature_eval.pose.bones.foreach_get("matrix", buf)
    mats = np.empty((n, 4, 4))
    mats[order] = buf.reshape(n, 4, 4).transpose(0, 2, 1)  # foreach layout is column-major
    if world:
        mats = np.array(armature_eval.matrix_world, dtype=np.float64) @ mats
    return mats


def write_values(collection, values: np.ndarray, prop: str = "value") -> None:
    """Write a float per item of a collection (e.g. ``Object.atlas.shape``). No update callbacks
    run: the caller tags the owner."""
    vals = np.ascontiguousarray(values, dtype=np.float32).reshape(-1)
    if vals.size != len(collection):
        raise ValueError(f"{vals.size} values for {len(collection)} items")
    if vals.size:
        collection.foreach_set(prop, vals)


def read_values(collection, prop: str = "value") -> np.ndarray:
    out = np.empty(len(collection), dtype=np.float32)
    if len(collection):
        collection.foreach_get(prop, out)
    return out.astype(np.float64)


def read_armature_pose(armature_eval: bpy.types.Object) -> np.ndarray:
    """(n, 4, 4) armature-space pose matrices of an evaluated armature, in ``pose.bones`` order."""
    n = len(armature_eval.pose.bones)
    buf = np.empty(n * 16, dtype=np.float32)
    armature_eval.pose.bones.foreach_get("matrix", buf)
    return buf.reshape(n, 4, 4).transpose(0, 2, 1).astype(np.float64)


def read_rest_matrices(armature: bpy.types.Object) -> np.ndarray:
    """(n, 4, 4) armature-space rest matrices (``Bone.matrix_local``), in ``pose.bones`` order."""
    bones = armature.data.bones
    n = len(bones)
    buf = np.empty(n * 16, dtype=np.float32)
    bones.foreach_get("matrix_local", buf)
    mats = buf.reshape(n, 4, 4).transpose(0, 2, 1).astype(np.float64)
    order = {b.name: i for i, b in enumerate(bones)}
    return mats[[order[pb.name] for pb in armature.pose.bones]]
