"""Build a character from a rig plan in mode-grouped passes (learned from Rigify's stages):

1. ``armature``: armature datablock + object, bone collections;
2. ``edit``: ONE Edit-mode pass creating every bone (name, parent, length, ``matrix`` = the joint's
   rest frame; no auto-orientation, nothing connected), bone settings, collection membership; a
   second short pass compensates Blender's roll imprecision for bones pointing near -Y;
3. ``pose``: rotation mode XYZ on every pose bone;
4. ``mesh``: vertices/polygons/UVs/smooth shading, vertex groups, shape keys (bulk, via the bridge),
   material, parenting (identity parent inverse) and the Armature modifier;
5. ``params``: the parameter collections on ``Object.atlas`` and flags;
6. ``drivers``: the driver plan.

:func:`build_character` times every pass (``BuildReport``) for the headless summary and benchmarks.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Matrix

from .. import character
from ..bridge import armature_io, mesh_io
from ..core import Params
from ..core import driverplan as dp
from ..core import rigplan as rp
from ..core.errors import AtlasModelError
from ..drivers import native as drivers_native
from ..drivers.correctives import sink as corrective_sink
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["SKIN_MATERIAL", "BuildReport", "build_character", "rebuild_drivers"]

SKIN_MATERIAL = "ATLAS_skin"
ROLL_TOLERANCE = 5e-7  # rad: rest-roll error above which a compensating Edit-mode pass runs
MAX_ROLL_PASSES = 2
SKIN_COLOR = (0.87, 0.60, 0.47, 1.0)


@dataclass
class BuildReport:
    timings: dict[str, float] = field(default_factory=dict)
    num_bones: int = 0
    num_vertices: int = 0
    num_shape_keys: int = 0
    num_drivers: int = 0
    num_vertex_groups: int = 0
    rest_roll_error: float = 0.0  # worst remaining rest-roll error (rad) after compensation

    @property
    def total(self) -> float:
        return sum(self.timings.values())


class _Timer:
    def __init__(self, report: BuildReport):
        self.report = report
        self.t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.report.timings[name] = self.report.timings.get(name, 0.0) + now - self.t
        self.t = now


def _ensure_object_mode(context) -> None:
    obj = getattr(context, "active_object", None)
    if obj is not None and obj.mode != "OBJECT":
        with context.temp_override(active_object=obj, object=obj):
            bpy.ops.object.mode_set(mode="OBJECT")


def _skin_material() -> bpy.types.Material:
    mat = bpy.data.materials.get(SKIN_MATERIAL)
    if mat is None:
        mat = bpy.data.materials.new(SKIN_MATERIAL)
        mat.diffuse_color = SKIN_COLOR  # Workbench / viewport
        mat.roughness = 0.55
        try:
            if mat.node_tree is None:  # Blender < 5: node trees are opt-in
                mat.use_nodes = True
            bsdf = mat.node_tree.nodes.get("Principled BSDF")
            if bsdf is not None:
                bsdf.inputs["Base Color"].default_value = SKIN_COLOR
                bsdf.inputs["Roughness"].default_value = 0.55
        except (AttributeError, KeyError, TypeError):  # node API differences across versions
            pass
    return mat


def _mode_set(context, rig, view_layer, mode: str) -> None:
    view_layer.objects.active = rig  # mode_set acts on the view layer's active object
    with context.temp_override(
        active_object=rig, object=rig, view_layer=view_layer, selected_objects=[rig], selected_editable_objects=[rig]
    ):
        bpy.ops.object.mode_set(mode=mode)


def _twist_errors(rig, plan: rp.RigPlan) -> np.ndarray:
    """Per bone, the rotation about its own Y axis by which Blender's rest matrix misses the plan."""
    out = np.zeros(len(plan.bones))
    bones = rig.data.bones
    for k, b in enumerate(plan.bones):
        e = b.matrix[:3, :3].T @ np.array(bones[b.name].matrix_local, dtype=np.float64)[:3, :3]
        out[k] = 0.5 * (e[0, 2] - e[2, 0])
    return out


def _twisted(matrix: np.ndarray, angle: float) -> Matrix:
    c, s = np.cos(angle), np.sin(angle)
    ry = np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return Matrix((matrix @ ry).tolist())


def _edit_bones(context, rig, plan: rp.RigPlan, view_layer) -> float:
    """One Edit-mode pass creating every bone; returns the worst remaining rest-roll error.

    Blender keeps a bone as head/tail/roll and rebuilds its matrix with a formula that loses
    precision for bones pointing near -Y (eyes and toes of a character facing -Y: ~1e-5 of roll).
    The error is systematic, so when it exceeds :data:`ROLL_TOLERANCE` a second Edit-mode pass sets
    each bone's matrix pre-twisted by its measured error (at most MAX_ROLL_PASSES passes).
    """
    arm = rig.data
    colls = {name: arm.collections.new(name) for name in plan.collections}
    _mode_set(context, rig, view_layer, "EDIT")
    try:
        ebs = arm.edit_bones
        created = []
        for b in plan.bones:  # create all first (parents precede children)
            eb = ebs.new(b.name)
            eb.head = (0.0, 0.0, 0.0)
            eb.tail = (0.0, b.length, 0.0)
            created.append(eb)
        for b, eb in zip(plan.bones, created):
            if b.parent_index >= 0:
                eb.parent = created[b.parent_index]
            eb.use_connect = b.use_connect
            eb.matrix = Matrix(b.matrix.tolist())  # rest frame; the length is kept; no auto-orientation
            eb.inherit_scale = b.inherit_scale
            eb.use_deform = b.use_deform
            eb.use_local_location = b.use_local_location
            eb.use_inherit_rotation = True
            colls[b.collection].assign(eb)
    finally:
        _mode_set(context, rig, view_layer, "OBJECT")
    for coll in colls.values():  # empty collections are noise
        if not coll.bones:
            arm.collections.remove(coll)
    err = _twist_errors(rig, plan)
    correction = np.zeros_like(err)
    for _ in range(MAX_ROLL_PASSES):
        if np.abs(err).max(initial=0.0) <= ROLL_TOLERANCE:
            break
        correction -= err
        _mode_set(context, rig, view_layer, "EDIT")
        try:
            ebs = arm.edit_bones
            for b, c in zip(plan.bones, correction):  # every bone: entering Edit mode re-derived all rolls
                ebs[b.name].matrix = _twisted(b.matrix, c)
        finally:
            _mode_set(context, rig, view_layer, "OBJECT")
        err = _twist_errors(rig, plan)
    return float(np.abs(err).max(initial=0.0))


def _fill_params(rig, model, plan: rp.RigPlan, model_path: str) -> None:
    a = rig.atlas
    lay = plan.layout
    a.role = "RIG"
    a.model_path = model_path or ""
    a.model_name = model.name
    a.fingerprint = plan.fingerprint
    a.has_correctives = lay.has_correctives
    for coll in (a.shape, a.expression, a.skeleton, a.attributes, a.attribute_groups_ui, a.expression_groups_ui):
        coll.clear()
    for n in lay.shape_names:
        a.shape.add().name = n
    for n in lay.expression_names:
        a.expression.add().name = n
    for n in lay.latent_names:
        a.skeleton.add().name = n
    for n, g, k in zip(lay.attribute_names, lay.attribute_groups, lay.attribute_kinds):
        item = a.attributes.add()
        item.name, item.group, item.kind = n, g, k
    for g in lay.attribute_group_names():
        a.attribute_groups_ui.add().name = g
    for g in lay.expression_group_names():
        a.expression_groups_ui.add().name = g


def build_character(
    context,
    model,
    model_path: str = "",
    name: str = "ATLAS",
    params: Params | None = None,
    collection: bpy.types.Collection | None = None,
    scene: bpy.types.Scene | None = None,
    report: BuildReport | None = None,
) -> bpy.types.Object:
    """Create a character (armature + body mesh) in ``collection`` (default: the scene's active
    collection) and return the armature object, selected and active."""
    report = report if report is not None else BuildReport()
    timer = _Timer(report)
    scene = scene or context.scene
    view_layer = context.view_layer if scene == context.scene else scene.view_layers[0]
    if collection is None:
        collection = view_layer.active_layer_collection.collection if view_layer is not None else scene.collection
    _ensure_object_mode(context)
    plan = rp.plan_rig(model, name)
    dplan = dp.plan_drivers(model, plan.mesh)
    timer.lap("plan")

    # 1. armature
    arm = bpy.data.armatures.new(f"{name}_armature")
    arm.display_type = "OCTAHEDRAL"
    rig = bpy.data.objects.new(name, arm)
    rig.rotation_mode = "XYZ"
    rig.show_in_front = True
    collection.objects.link(rig)
    view_layer.update()  # make the new base known to the view layer (mode_set needs it)
    timer.lap("armature")

    # 2. edit bones (one Edit-mode pass, plus a roll-compensation pass when Blender's precision needs it)
    report.rest_roll_error = _edit_bones(context, rig, plan, view_layer)
    timer.lap("edit_bones")

    # 3. pose settings
    armature_io.set_rotation_mode(rig, "XYZ")
    timer.lap("pose")

    # 4. mesh
    sizes, corners, uvs = rp.mesh_topology(model)
    me = mesh_io.create_mesh(plan.mesh.name, model.template, sizes, corners, uvs, smooth=plan.mesh.smooth)
    me.materials.append(_skin_material())
    body = bpy.data.objects.new(plan.mesh.name, me)
    collection.objects.link(body)
    body.parent = rig
    body.matrix_parent_inverse = Matrix.Identity(4)
    body.atlas.role = "BODY"
    timer.lap("mesh")
    mesh_io.set_vertex_groups(body, plan.mesh.vertex_groups, rp.vertex_group_weights(model))
    timer.lap("vertex_groups")
    for mod_spec in plan.mesh.modifiers:
        mod = body.modifiers.new(mod_spec.name, mod_spec.type)
        mod.object = rig
        for k, v in mod_spec.settings.items():
            setattr(mod, k, v)
    mesh_io.add_shape_keys(
        body,
        plan.mesh.shape_keys,
        lambda spec: None if spec.kind in ("basis", "corrective") else rp.shape_key_coordinates(model, spec),
    )
    timer.lap("shape_keys")

    # 5. parameters
    _fill_params(rig, model, plan, model_path)
    rig.atlas.body = body
    timer.lap("params")

    # 6. drivers
    fcs = drivers_native.apply_plan(dplan, rig, me.shape_keys)
    timer.lap("drivers")

    character.apply_corrective_flag(rig)
    if model.has_correctives:  # 7. live-corrective sink (helper object + Geometry Nodes modifier)
        corrective_sink.ensure(rig)
    timer.lap("correctives")
    if params is not None:
        character.set_params(rig, params, model)
    rig.update_tag()
    for o in view_layer.objects.selected:
        o.select_set(False)
    rig.select_set(True)
    view_layer.objects.active = rig
    timer.lap("finish")
    report.num_bones = len(plan.bones)
    report.num_vertices = model.num_vertices
    report.num_shape_keys = len(plan.mesh.shape_keys)
    report.num_drivers = len(fcs)
    report.num_vertex_groups = len(plan.mesh.vertex_groups)
    log.info(
        "built character '%s' (%d bones, %d vertices, %d shape keys, %d drivers) in %.3f s",
        rig.name,
        report.num_bones,
        report.num_vertices,
        report.num_shape_keys,
        report.num_drivers,
        report.total,
    )
    return rig


def rebuild_drivers(rig, model=None) -> int:
    """Recreate every driver of a character from its model (idempotent; repairs edited or deleted
    drivers, and picks up new coefficients after a model update). Shape-key names are deterministic
    from the model, so the plan matches the body. Raises :class:`AtlasModelError` when the model's
    joints, rest frames or parameter counts no longer match the rig (recreate the character then)."""
    model = model or character.model_for(rig)
    a = rig.atlas
    sizes = (len(a.shape), len(a.expression), len(a.skeleton), len(a.attributes))
    if sizes != (model.num_shape, model.num_expression, model.num_skeleton, model.num_attributes):
        raise AtlasModelError(f"'{rig.name}' has other parameter counts than its model; recreate the character")
    bones = rig.data.bones
    if len(bones) != model.num_joints or any(n not in bones for n in model.joint_names):
        raise AtlasModelError(f"'{rig.name}' has other bones than its model's joints; recreate the character")
    rest = np.array([np.array(bones[n].matrix_local) for n in model.joint_names])
    if np.abs(rest - model.joint_rest_matrices).max() > 1e-4:
        raise AtlasModelError(f"the rest skeleton of '{rig.name}' differs from its model; recreate the character")
    body = character.body_of(rig)
    plan = dp.plan_drivers(model, rp.plan_mesh(model))
    key = body.data.shape_keys if body is not None else None
    drivers_native.remove_drivers(rig, key)
    fcs = drivers_native.apply_plan(plan, rig, key)
    a.fingerprint = rp.rig_fingerprint(model)
    a.model_name = model.name
    rig.update_tag()
    return len(fcs)
