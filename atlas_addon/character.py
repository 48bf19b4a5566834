"""A character = an armature object holding the parameters (``Object.atlas``, role RIG) plus its
body mesh (child, role BODY), the hidden identity stage sharing the body's mesh (role STAGE) and
the live-corrective helper (role HELPER). Helpers to find them, resolve their model, read/write
parameters and apply the identity to what Blender evaluates (:func:`apply_identity`)."""

from __future__ import annotations

import logging

import bpy
import numpy as np

from . import preferences
from .bridge import armature_io, mesh_io
from .core import Params, caches, load_model, naming, ranges
from .core import identity as ident
from .core import rigplan as rp
from .core.errors import AtlasError, AtlasModelError, ParamsError
from .core.kinds import IDENTITY_GROUPS, ParamGroup, Role
from .core.rotation import channel_rotations, matrix_to_euler_xyz
from .log import get_logger, log_once

log = get_logger(__name__)

__all__ = [
    "active_rig",
    "apply_corrective_flag",
    "apply_identity",
    "body_of",
    "bone_order",
    "fingerprint_mismatch",
    "get_params",
    "is_rig",
    "iter_rigs",
    "key_owner",
    "keyframe_params",
    "model_for",
    "preset_names_for",
    "problems",
    "reset_params",
    "resolve_model",
    "rig_of",
    "scene_rigs",
    "set_params",
]


def is_rig(obj) -> bool:
    return obj is not None and obj.type == "ARMATURE" and obj.atlas.role == Role.RIG


def rig_of(obj):
    """The character rig an object belongs to (itself, or the parent of its body), else None."""
    if obj is None:
        return None
    if is_rig(obj):
        return obj
    if obj.atlas.role == Role.BODY and is_rig(obj.parent):
        return obj.parent
    return None


def active_rig(context):
    return rig_of(getattr(context, "active_object", None))


_SCENE_RIGS = caches.cache(
    "scene_rigs", caches.Lifetime.BLEND, "names of the character rigs per scene session_uid (signature: data sizes)"
)


def scene_rigs(scene) -> list:
    """The character rigs of a scene, cheap enough for every depsgraph update (the handlers): the
    names are cached per scene and rescanned when objects are added, removed or renamed."""
    key = scene.session_uid
    sig = (scene.name, len(bpy.data.objects), len(bpy.data.armatures))
    cached = _SCENE_RIGS.get(key)
    if cached is None or cached[0] != sig:
        names = [o.name for o in scene.objects if o.type == "ARMATURE" and o.atlas.role == Role.RIG]
        cached = _SCENE_RIGS[key] = (sig, names)
    objs = scene.objects
    out = []
    for n in cached[1]:
        o = objs.get(n)
        if o is None or o.type != "ARMATURE" or o.atlas.role != Role.RIG:
            _SCENE_RIGS.pop(key, None)  # renamed or removed: rescan next time
            continue
        out.append(o)
    return out


def iter_rigs(scene):
    return [o for o in scene.objects if is_rig(o)]


def body_of(rig):
    """The body mesh of a rig (the ``atlas.body`` pointer, else a child with role BODY: a wrong
    pointer is reported once; :func:`atlas_addon.rig.repair.repair_character` fixes it)."""
    body = rig.atlas.body
    if body is not None and body.type == "MESH" and body.parent == rig:
        return body
    for child in rig.children:
        if child.type == "MESH" and child.atlas.role == Role.BODY:
            if body is not None:  # (None: a character from before the pointer, or a mesh-only copy)
                log_once(
                    log,
                    f"body-pointer:{rig.name}",
                    f"'{rig.name}': atlas.body points at '{body.name}', not its body mesh; using '{child.name}' "
                    "(Repair Character fixes the pointer)",
                    level=logging.WARNING,
                )
            return child
    return None


def problems(rig, model=None) -> list[str]:
    """What is broken on a character, for the user (read-only; [] when it is whole). The live
    corrective sink is checked by :func:`atlas_addon.drivers.correctives.sink.helper_problem`."""
    out = []
    body = body_of(rig)
    if body is None:
        return ["it has no body mesh (recreate the character)"]
    if rig.atlas.body != body:
        out.append("its body pointer (atlas.body) does not point at its body mesh")
    if not any(m.type == "ARMATURE" and m.object == rig for m in body.modifiers):
        out.append("its body has no Armature modifier deforming it with this rig")
    key = body.data.shape_keys
    if key is None:
        out.append("its body has no shape keys (they carry the shape drivers)")
    elif naming.BASIS_KEY not in key.key_blocks or naming.CORRECTIVE_KEY not in key.key_blocks:
        out.append("its body lost the Basis or the corrective shape key")
    if model is not None and len(body.data.vertices) != expected_vertices(rig, model):
        out.append(f"its body has {len(body.data.vertices)} vertices, its model {expected_vertices(rig, model)}")
    return out


def expected_vertices(rig, model) -> int:
    """How many vertices the character's body should have: its model's, or those of the level of
    detail it uses (``Object.atlas.lod``, see atlas_addon.rig.lod)."""
    name = rig.atlas.lod
    if name and name in model.lod_names:
        return int(model.lod(name)[1].shape[0])
    return model.num_vertices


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


_FINGERPRINTS = caches.model_cache("rig_fingerprints", "rigplan.rig_fingerprint of each model")


def model_fingerprint(model) -> str:
    """:func:`rig_fingerprint` of a model, cached per model object."""
    fp = _FINGERPRINTS.get(model)
    if fp is None:
        fp = _FINGERPRINTS[model] = rp.rig_fingerprint(model)
    return fp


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


def lod_names_for(path: str) -> list[str]:
    """LOD names of the model new characters would use (empty for a broken/missing model)."""
    try:
        return list(resolve_model(path or default_model_setting()).lod_names)
    except Exception:  # noqa: BLE001 - the UI lists no LODs for a broken/missing model
        return []


_ORDER_CACHE = caches.cache(
    "bone_orders", caches.Lifetime.BLEND, "joint index of each pose bone, by rig session_uid (signature: bone names)"
)


def bone_order(rig, model) -> np.ndarray:
    """``order[k]`` = the joint of ``rig.pose.bones[k]`` (cached; checked against the bone names)."""
    names = tuple(pb.name for pb in rig.pose.bones)
    key = rig.session_uid
    hit = _ORDER_CACHE.get(key)
    if hit is not None and hit[0] == names and hit[2] is model:
        return hit[1]
    if len(names) != model.num_joints:
        raise AtlasModelError(f"'{rig.name}' has {len(names)} bones but its model has {model.num_joints} joints")
    try:
        order = armature_io.bone_order(rig, model.joint_names)
    except KeyError as exc:
        raise AtlasModelError(f"'{rig.name}' has a bone the model does not know: {exc}") from None
    _ORDER_CACHE[key] = (names, order, model)
    return order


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
    """Joint-order Euler XYZ pose from the pose bones' rotation channels. Bones a user switched to
    another rotation mode are converted by :func:`~atlas_addon.core.rotation.channel_rotations`, the
    conversion the live correctives use too, so parameters and correctives always agree."""
    pose = armature_io.read_pose_rotations(rig, order)
    modes = [pb.rotation_mode for pb in rig.pose.bones]
    other = [k for k, m in enumerate(modes) if m != "XYZ"]
    if other:
        eul, quat, aa = armature_io.read_rotation_channels(rig)
        rot = channel_rotations([modes[k] for k in other], eul[other], quat[other], aa[other])
        pose[order[other]] = matrix_to_euler_xyz(rot)
    return pose


def _object_rotation(obj) -> np.ndarray:
    """Euler XYZ of an object's rotation channels in any rotation mode (same conversion as bones)."""
    if obj.rotation_mode == "XYZ":
        return np.array(obj.rotation_euler, dtype=np.float64)
    rot = channel_rotations(
        [obj.rotation_mode],
        np.array([obj.rotation_euler], dtype=np.float32),
        np.array([obj.rotation_quaternion], dtype=np.float32),
        np.array([obj.rotation_axis_angle], dtype=np.float32),
    )
    return matrix_to_euler_xyz(rot[0])


def get_params(rig, model=None) -> Params:
    """Parameters stored on a rig (pose from its pose bones, global transform from the object)."""
    model = model or model_for(rig)
    _check_sizes(rig, model)
    a = rig.atlas
    order = bone_order(rig, model)
    grot = _object_rotation(rig)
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
    limits = (
        (a.shape, p.shape, ranges.SHAPE_RANGE),
        (a.expression, p.expression, ranges.EXPRESSION_RANGE),
        (a.skeleton, p.skeleton, ranges.LATENT_RANGE),
        (a.attributes, p.skeletal_attributes, ranges.ATTRIBUTE_RANGE),
    )
    for coll, vec, (lo, hi) in limits:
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
    apply_identity(rig, model)


_GROUP_COLLECTIONS = {
    ParamGroup.SHAPE: "shape",
    ParamGroup.EXPRESSION: "expression",
    ParamGroup.SKELETON: "skeleton",
    ParamGroup.ATTRIBUTES: "attributes",
}
#: the parameter groups :func:`apply_identity` applies (the Key's mirror, then the bone channels)
APPLIED_GROUPS = tuple(_GROUP_COLLECTIONS)


def identity_values(rig) -> dict[ParamGroup, np.ndarray]:
    """The identity parameters stored on a rig (float64 of Blender's float32), by group."""
    a = rig.atlas
    return {g: armature_io.read_values(getattr(a, name)) for g, name in _GROUP_COLLECTIONS.items()}


def key_owner(rig, key):
    """The *other* character whose body mesh (and Key) ``rig``'s body uses, else None: ``rig`` is a
    linked duplicate (Alt+D) and must not write into that Key. Alt+D copies the rig's pointer to its
    identity stage, and the stage names its character (its parent) and shares that character's mesh:
    a cheap test, and no ID pointer that would keep a deleted character alive."""
    st = rig.atlas.identity_stage
    owner = st.parent if st is not None else None
    if owner is None or owner == rig or not is_rig(owner):
        return None
    other = body_of(owner)
    if other is None or other.data.shape_keys != key:
        return None
    return owner


def apply_identity(rig, model=None, groups=APPLIED_GROUPS, values=None, force: bool = False) -> bool:
    """Make what Blender evaluates show the rig's identity parameters (docs/rig.md, "Evaluation path"):

    * surface shape and expressions → the Key's mirror arrays (the shape-key drivers read them);
    * skeleton latents and skeletal attributes → the planned pose-bone location and scale channels
      (:class:`~atlas_addon.core.identity.BoneChannels`); other channels are left alone.

    ``values`` (group → array) replaces the stored parameters (the handlers pass animated values
    before Blender has flushed them); ``groups`` limits the work to what changed (a slider's own
    group). Only what differs is written, and only what is written is tagged (``force`` writes and
    tags everything). A Key another character owns (:func:`key_owner`: a linked duplicate) is never
    written. Returns True if anything was written."""
    model = model or model_for(rig)
    vals = values if values is not None else identity_values(rig)
    wrote = False
    key_groups = [g for g in groups if g in ident.MIRROR_PROPERTIES]
    body = body_of(rig) if key_groups else None
    key = body.data.shape_keys if body is not None else None
    if key is not None and key_owner(rig, key) is None:
        key_wrote = False
        for g in key_groups:
            prop = ident.MIRROR_PROPERTIES[g]
            want = np.asarray(vals[g], dtype=np.float32).astype(np.float64)
            if not want.size:
                continue
            cur = mesh_io.read_id_array(key, prop)
            if force or cur is None or cur.shape != want.shape or not np.array_equal(cur, want):
                mesh_io.write_id_array(key, prop, want)
                key_wrote = True
        if key_wrote:
            key.update_tag()
            wrote = True
    if ParamGroup.SKELETON in groups or ParamGroup.ATTRIBUTES in groups:
        wrote |= _apply_bone_channels(rig, model, vals[ParamGroup.SKELETON], vals[ParamGroup.ATTRIBUTES], force)
    return wrote


def _apply_bone_channels(rig, model, skeleton, offsets, force: bool) -> bool:
    plan = ident.bone_channels(model)
    if len(rig.pose.bones) != plan.num_joints:
        return False
    order = bone_order(rig, model)
    loc, scale = plan.channels(skeleton, offsets)
    cur_loc = armature_io.read_bone_vectors(rig, "location")
    cur_scale = armature_io.read_bone_vectors(rig, "scale")
    new_loc = cur_loc.copy()
    new_scale = cur_scale.copy()
    lmask = plan.location_mask[order]
    new_loc[lmask] = loc[order][lmask]
    smask = plan.scale_mask[order]
    new_scale[smask] = scale[order][smask, None]
    wrote = False
    if force or not np.array_equal(new_loc, cur_loc):
        armature_io.write_bone_vectors(rig, "location", new_loc)
        wrote = True
    if force or not np.array_equal(new_scale, cur_scale):
        armature_io.write_bone_vectors(rig, "scale", new_scale)
        wrote = True
    if wrote:
        rig.update_tag()
    return wrote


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


def reset_params(rig, groups, subgroup: str = "", model=None) -> None:
    """Zero groups of a character's parameters (:class:`~atlas_addon.core.kinds.ParamGroup` values:
    shape, expression, skeleton, attributes, pose, transform): the one place a reset is done, for
    the API, the operators and the panels' per-group buttons.

    ``subgroup`` limits ``expression`` to one expression group (Face panel) and ``attributes`` to
    one attribute group (Skeleton panel); naming a subgroup without such parameters is an error.
    Only what is reset is written (a shape reset leaves the pose bones and their rotation modes
    alone). Resetting part of the identity (shape, skeleton, attributes) clears the stored preset
    name: the preset no longer describes the body.
    """
    try:
        wanted = [ParamGroup(g) for g in groups]
    except ValueError as exc:
        known = ", ".join(ParamGroup)
        raise ParamsError(f"unknown parameter group: {exc} (groups: {known})") from None
    model = model or model_for(rig)
    p = get_params(rig, model)
    a = rig.atlas
    masks: dict[ParamGroup, np.ndarray] = {}
    if subgroup:
        masks = {
            ParamGroup.EXPRESSION: np.array([naming.expression_group(it.name) == subgroup for it in a.expression]),
            ParamGroup.ATTRIBUTES: np.array([it.group == subgroup for it in a.attributes]),
        }
        if not any(masks[g].any() for g in wanted if g in masks):
            raise AtlasError(f"no parameters in group '{subgroup}'")
    fields = {
        ParamGroup.SHAPE: (p.shape,),
        ParamGroup.EXPRESSION: (p.expression,),
        ParamGroup.SKELETON: (p.skeleton,),
        ParamGroup.ATTRIBUTES: (p.skeletal_attributes,),
        ParamGroup.POSE: (p.pose,),
        ParamGroup.TRANSFORM: (p.global_rotation, p.global_translation),
    }
    for g in wanted:
        for vec in fields[g]:
            if g in masks:
                vec[masks[g]] = 0.0
            else:
                vec[...] = 0.0
    set_params(rig, p, model, pose=ParamGroup.POSE in wanted, transform=ParamGroup.TRANSFORM in wanted)
    if any(g in IDENTITY_GROUPS for g in wanted):
        a.preset = ""


def apply_corrective_flag(rig) -> None:
    """Mute/unmute the corrective shape key from ``atlas.correctives`` (the evaluator also reads it)."""
    if not is_rig(rig):
        return
    body = body_of(rig)
    if body is None or body.data.shape_keys is None:
        return
    kb = body.data.shape_keys.key_blocks.get(naming.CORRECTIVE_KEY)
    if kb is not None:
        kb.mute = not (rig.atlas.correctives and rig.atlas.has_correctives)
        body.data.shape_keys.update_tag()
