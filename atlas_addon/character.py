"""A character = an armature object holding the parameters (``Object.atlas``, role RIG) plus its
body mesh (child, role BODY). Helpers to find them, resolve their model and read/write parameters."""

from __future__ import annotations

import logging

import bpy
import numpy as np

from . import preferences
from .bridge import armature_io, mesh_io
from .core import Params, load_model
from .core import rigplan as rp
from .core.errors import AtlasModelError
from .core.rotation import matrix_to_euler_xyz, quat_xyzw_to_matrix
from .log import get_logger, log_once

log = get_logger(__name__)

__all__ = [
    "active_rig",
    "apply_corrective_flag",
    "body_of",
    "bone_order",
    "fingerprint_mismatch",
    "get_params",
    "is_rig",
    "iter_rigs",
    "keyframe_params",
    "model_for",
    "preset_names_for",
    "resolve_model",
    "rig_of",
    "set_params",
]


def is_rig(obj) -> bool:
    return obj is not None and obj.type == "ARMATURE" and obj.atlas.role == "RIG"


def rig_of(obj):
    """The character rig an object belongs to (itself, or the parent of its body), else None."""
    if obj is None:
        return None
    if is_rig(obj):
        return obj
    if obj.atlas.role == "BODY" and is_rig(obj.parent):
        return obj.parent
    return None


def active_rig(context):
    return rig_of(getattr(context, "active_object", None))


def iter_rigs(scene):
    return [o for o in scene.objects if is_rig(o)]


def body_of(rig):
    """The body mesh of a rig (the ``atlas.body`` pointer, else a child with role BODY)."""
    body = rig.atlas.body
    if body is not None and body.type == "MESH" and body.parent == rig:
        return body
    for child in rig.children:
        if child.type == "MESH" and child.atlas.role == "BODY":
            return child
    return None


def _prefs_default_model() -> str:
    prefs = preferences.get_preferences()
    return prefs.default_model_path if prefs is not None else ""


def default_model_setting() -> str:
    """Model file for new characters: the preferences' default file, or "" (the built-in body)."""
    return _prefs_default_model()


def resolve_model(path: str | None = ""):
    """Model for a stored path ("" = the built-in body; "//…" = relative to the .blend). Cached by the core."""
    if path:
        return load_model(bpy.path.abspath(path))
    return load_model(None)


def model_for(rig):
    return resolve_model(rig.atlas.model_path)


_FINGERPRINTS: dict[int, tuple[object, str]] = {}


def model_fingerprint(model) -> str:
    """:func:`rig_fingerprint` of a model, cached per model object."""
    hit = _FINGERPRINTS.get(id(model))
    if hit is None or hit[0] is not model:
        hit = (model, rp.rig_fingerprint(model))
        _FINGERPRINTS[id(model)] = hit
    return hit[1]


def fingerprint_mismatch(rig, model) -> bool:
    """True if the rig was built from a different version of its model (drivers may be stale)."""
    fp = rig.atlas.fingerprint
    return bool(fp) and fp != model_fingerprint(model)


def preset_names_for(path: str) -> list[str]:
    """Preset names of the model new characters would use ("" = the preferences' default or built-in)."""
    try:
        return list(resolve_model(path or default_model_setting()).preset_names)
    except Exception:  # noqa: BLE001 - the UI lists no presets for a broken/missing model
        return []


_ORDER_CACHE: dict[int, tuple[tuple[str, ...], np.ndarray]] = {}


def bone_order(rig, model) -> np.ndarray:
    names = tuple(pb.name for pb in rig.pose.bones)
    key = rig.as_pointer()
    hit = _ORDER_CACHE.get(key)
    if hit is not None and hit[0] == names:
        return hit[1]
    if len(names) != model.num_joints:
        raise AtlasModelError(f"'{rig.name}' has {len(names)} bones but its model has {model.num_joints} joints")
    try:
        order = armature_io.bone_order(rig, model.joint_names)
    except KeyError as exc:
        raise AtlasModelError(f"'{rig.name}' has a bone the model does not know: {exc}") from None
    _ORDER_CACHE[key] = (names, order)
    return order


def clear_caches() -> None:
    _ORDER_CACHE.clear()
    _FINGERPRINTS.clear()


def _check_sizes(rig, model) -> None:
    a = rig.atlas
    got = (len(a.shape), len(a.expression), len(a.skeleton), len(a.attributes))
    want = (model.num_shape, model.num_expression, model.num_skeleton, model.num_attributes)
    if got != want:
        raise AtlasModelError(
            f"'{rig.name}' stores {got} (shape, expression, skeleton, attribute) parameters "
            f"but its model has {want}; rebuild the character"
        )


def _pose_from_bones(rig, order: np.ndarray) -> np.ndarray:
    pose = armature_io.read_pose_rotations(rig, order)
    for k, pb in enumerate(rig.pose.bones):  # bones a user switched to another rotation mode
        if pb.rotation_mode == "XYZ":
            continue
        if pb.rotation_mode == "QUATERNION":
            w, x, y, z = pb.rotation_quaternion
            m = quat_xyzw_to_matrix(np.array([x, y, z, w]))
        elif pb.rotation_mode == "AXIS_ANGLE":
            m = np.array(pb.matrix_basis.to_3x3().normalized())
        else:
            m = np.array(pb.rotation_euler.to_matrix())
        pose[order[k]] = matrix_to_euler_xyz(m)
    return pose


def get_params(rig, model=None) -> Params:
    """Parameters stored on a rig (pose from its pose bones, global transform from the object)."""
    model = model or model_for(rig)
    _check_sizes(rig, model)
    a = rig.atlas
    order = bone_order(rig, model)
    if rig.rotation_mode == "XYZ":
        grot = np.array(rig.rotation_euler, dtype=np.float64)
    else:
        grot = matrix_to_euler_xyz(np.array(rig.matrix_basis.to_3x3().normalized()))
    return Params(
        shape=armature_io.read_values(a.shape),
        expression=armature_io.read_values(a.expression),
        skeleton=armature_io.read_values(a.skeleton),
        skeletal_attributes=armature_io.read_values(a.attributes),
        pose=_pose_from_bones(rig, order),
        global_rotation=grot,
        global_translation=np.array(rig.location, dtype=np.float64),
    )


def set_params(rig, params: Params, model=None, pose: bool = True, transform: bool = True) -> None:
    """Write all parameters: identity onto ``Object.atlas``, pose onto the pose bones (rotation mode
    XYZ), global rotation/translation onto the object. One depsgraph tag at the end."""
    model = model or model_for(rig)
    _check_sizes(rig, model)
    if fingerprint_mismatch(rig, model):
        log_once(
            log,
            f"fingerprint:{rig.name}",
            f"'{rig.name}' was built from another version of its model; "
            "its drivers may not match the model: use 'Rebuild Drivers' or recreate the character",
            level=logging.WARNING,
        )
    p = params.resolved(model)  # raises ParamsError when vectors are too long
    a = rig.atlas
    ranges = (
        (a.shape, p.shape, rp.SHAPE_RANGE),
        (a.expression, p.expression, rp.EXPRESSION_RANGE),
        (a.skeleton, p.skeleton, rp.LATENT_RANGE),
        (a.attributes, p.skeletal_attributes, rp.ATTRIBUTE_RANGE),
    )
    for coll, vec, (lo, hi) in ranges:
        if vec.size and (vec.min() < lo or vec.max() > hi):
            log.warning("parameters outside [%g, %g] are clamped on '%s'", lo, hi, rig.name)
        armature_io.write_values(coll, np.clip(vec, lo, hi))
    if pose:
        order = bone_order(rig, model)
        for pb in rig.pose.bones:
            if pb.rotation_mode != "XYZ":
                pb.rotation_mode = "XYZ"
        armature_io.write_pose_rotations(rig, p.pose, order)
    if transform:
        rig.rotation_mode = "XYZ"
        rig.rotation_euler = [float(x) for x in p.global_rotation]
        rig.location = [float(x) for x in p.global_translation]
    rig.update_tag()
    body = body_of(rig)
    if body is not None and body.data.shape_keys is not None:
        body.data.shape_keys.update_tag()


def keyframe_params(rig, frame: float, identity: bool = False) -> int:
    """Insert keyframes for the current parameters at ``frame`` (pose bones in their rotation mode,
    object location/rotation, expressions; the identity collections with ``identity``)."""
    n = 0
    for pb in rig.pose.bones:
        prop = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(
            pb.rotation_mode, "rotation_euler"
        )
        pb.keyframe_insert(prop, frame=frame)
        n += 1
    rig.keyframe_insert("location", frame=frame)
    rig.keyframe_insert("rotation_euler", frame=frame)
    n += 2
    a = rig.atlas
    colls = [a.expression] + ([a.shape, a.skeleton, a.attributes] if identity else [])
    for coll in colls:
        for item in coll:
            item.keyframe_insert("value", frame=frame)
            n += 1
    return n


def apply_corrective_flag(rig) -> None:
    """Mute/unmute the corrective shape key from ``atlas.correctives`` (the evaluator also reads it)."""
    if not is_rig(rig):
        return
    body = body_of(rig)
    if body is None or body.data.shape_keys is None:
        return
    kb = body.data.shape_keys.key_blocks.get(rp.CORRECTIVE_KEY)
    if kb is not None:
        kb.mute = not (rig.atlas.correctives and rig.atlas.has_correctives)
        body.data.shape_keys.update_tag()


def corrective_key(rig):
    """The corrective shape key of a character (hook for the live-corrective evaluator), or None."""
    body = body_of(rig)
    if body is None or body.data.shape_keys is None:
        return None
    return body.data.shape_keys.key_blocks.get(rp.CORRECTIVE_KEY)


def write_corrective_offsets(rig, offsets: np.ndarray, model=None) -> None:
    """Set the corrective key to Basis + ``offsets`` (V, 3) (the live-corrective evaluator's write)."""
    body = body_of(rig)
    if body is None:
        raise AtlasModelError(f"'{rig.name}' has no body mesh")
    basis = mesh_io.read_shape_key_coordinates(body.data, rp.BASIS_KEY)
    mesh_io.write_shape_key_coordinates(body.data, rp.CORRECTIVE_KEY, basis + np.asarray(offsets, dtype=np.float32))
