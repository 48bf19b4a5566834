"""Armature and parameter bulk data via foreach_get/foreach_set.

Pose bones are addressed by joint index through :func:`bone_order` (Blender's pose-bone order
follows its bone tree, not necessarily the model's joint order).
"""

from __future__ import annotations

from collections.abc import Callable

import bpy
import numpy as np
from mathutils import Matrix

__all__ = [
    "bone_order",
    "create_bones",
    "read_armature_pose",
    "read_bone_vectors",
    "read_pose_matrices",
    "read_pose_rotations",
    "read_rest_matrices",
    "read_rotation_channels",
    "read_values",
    "set_channel_locks",
    "set_rotation_mode",
    "write_bone_vectors",
    "write_pose_channels",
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


def read_bone_vectors(armature: bpy.types.Object, prop: str) -> np.ndarray:
    """(n, 3) float32 of a pose-bone vector channel (``"location"``, ``"scale"``) in bone order."""
    n = len(armature.pose.bones)
    buf = np.empty(n * 3, dtype=np.float32)
    armature.pose.bones.foreach_get(prop, buf)
    return buf.reshape(n, 3)


def write_bone_vectors(armature: bpy.types.Object, prop: str, values: np.ndarray) -> None:
    """(n, 3) values into a pose-bone vector channel in bone order; the caller tags the object."""
    armature.pose.bones.foreach_set(prop, np.ascontiguousarray(values, dtype=np.float32).reshape(-1))


def set_channel_locks(armature: bpy.types.Object, location: np.ndarray, scale: np.ndarray) -> None:
    """Lock the transform tools out of pose-bone channels (bone order): ``location`` (n, 3) and
    ``scale`` (n,) booleans; True locks, False leaves the lock as it is (a user's)."""
    for pb, loc, sc in zip(armature.pose.bones, np.asarray(location, dtype=bool), np.asarray(scale, dtype=bool)):
        if loc.any():
            pb.lock_location = [bool(a or b) for a, b in zip(pb.lock_location, loc)]
        if sc:
            pb.lock_scale = (True, True, True)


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


def _mode_set(context, obj, view_layer, mode: str) -> None:
    view_layer.objects.active = obj  # mode_set acts on the view layer's active object
    with context.temp_override(
        active_object=obj,
        object=obj,
        view_layer=view_layer,
        selected_objects=[obj],
        selected_editable_objects=[obj],
    ):
        bpy.ops.object.mode_set(mode=mode)


def _roll_errors(armature: bpy.types.Object, names, matrices: np.ndarray) -> np.ndarray:
    """Per bone, the rotation about its own Y axis by which Blender's rest matrix misses the target."""
    bones = armature.data.bones
    out = np.zeros(len(names))
    for k, n in enumerate(names):
        e = matrices[k, :3, :3].T @ np.array(bones[n].matrix_local, dtype=np.float64)[:3, :3]
        out[k] = 0.5 * (e[0, 2] - e[2, 0])
    return out


def _twisted(matrix: np.ndarray, angle: float) -> Matrix:
    c, s = np.cos(angle), np.sin(angle)
    ry = np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return Matrix((matrix @ ry).tolist())


def create_bones(
    context,
    armature: bpy.types.Object,
    view_layer,
    names,
    parents: np.ndarray,
    matrices: np.ndarray,
    lengths: np.ndarray,
    tolerance: float = 5e-7,
    max_passes: int = 2,
    configure: Callable[[int, bpy.types.EditBone], None] | None = None,
) -> float:
    """Create bones with exact rest matrices in one Edit-mode pass; returns the worst rest-roll error.

    ``matrices`` (J, 4, 4) are rigid armature-space rest frames (bone +Y = the frame's +Y), parents
    precede children, nothing is connected or auto-oriented. Blender stores a bone as head/tail/roll
    and loses ~1e-5 rad of roll for bones pointing near -Y; the error is systematic, so up to
    ``max_passes`` extra passes set those matrices pre-twisted by the measured error.

    ``configure(k, edit_bone)`` is called for every bone after its parent is set and before its rest
    matrix is (the rig builder sets connection, inheritance, deform flags and bone collections
    there); the defaults are unconnected, deforming, local location, full scale inheritance. The rig
    builder and the export copy both create their bones here."""
    matrices = np.asarray(matrices, dtype=np.float64)
    _mode_set(context, armature, view_layer, "EDIT")
    try:
        ebs = armature.data.edit_bones
        created = []
        for n, length in zip(names, lengths):
            eb = ebs.new(n)
            eb.head = (0.0, 0.0, 0.0)
            eb.tail = (0.0, float(length), 0.0)
            created.append(eb)
        for k, eb in enumerate(created):
            p = int(parents[k])
            if p >= 0:
                eb.parent = created[p]
            eb.use_connect = False
            eb.use_deform = True
            eb.use_inherit_rotation = True
            eb.use_local_location = True
            eb.inherit_scale = "FULL"
            if configure is not None:
                configure(k, eb)
            eb.matrix = Matrix(matrices[k].tolist())  # rest frame; the length is kept; no auto-orientation
    finally:
        _mode_set(context, armature, view_layer, "OBJECT")
    err = _roll_errors(armature, names, matrices)
    correction = np.zeros_like(err)
    for _ in range(max_passes):
        if np.abs(err).max(initial=0.0) <= tolerance:
            break
        correction -= err
        _mode_set(context, armature, view_layer, "EDIT")
        try:
            ebs = armature.data.edit_bones
            for n, m, c in zip(names, matrices, correction):
                ebs[n].matrix = _twisted(m, c)
        finally:
            _mode_set(context, armature, view_layer, "OBJECT")
        err = _roll_errors(armature, names, matrices)
    return float(np.abs(err).max(initial=0.0))


def write_pose_channels(
    armature: bpy.types.Object, order: np.ndarray, quats_wxyz: np.ndarray, locs: np.ndarray
) -> None:
    """Quaternion rotations (J, 4) w-first and locations (J, 3) in joint order onto the pose bones
    (rotation mode QUATERNION, scale 1)."""
    pbs = armature.pose.bones
    for pb in pbs:
        if pb.rotation_mode != "QUATERNION":
            pb.rotation_mode = "QUATERNION"
    pbs.foreach_set("rotation_quaternion", np.ascontiguousarray(quats_wxyz[order], dtype=np.float32).reshape(-1))
    pbs.foreach_set("location", np.ascontiguousarray(locs[order], dtype=np.float32).reshape(-1))
    pbs.foreach_set("scale", np.ones(len(pbs) * 3, dtype=np.float32))
