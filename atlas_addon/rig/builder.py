"""Build a character from a rig plan in named stages, as one transaction.

Stages (:data:`STAGES`, learned from Rigify's staged generation; each is timed in ``BuildReport``):

1. ``plan``: the rig and driver plans (bpy-free) and the check that Blender can hold every name;
2. ``armature``: armature datablock + object, linked into the collection;
3. ``edit_bones``: ONE Edit-mode pass creating every bone (name, parent, length, ``matrix`` = the
   joint's rest frame; no auto-orientation, nothing connected), bone settings, collection
   membership; a second short pass compensates Blender's roll imprecision for bones near -Y;
4. ``pose``: rotation mode XYZ on every pose bone; the planned location/scale channels locked;
5. ``mesh``: vertices/polygons/UVs/smooth shading, material, parenting (identity parent inverse);
6. ``vertex_groups``: one group per joint (bulk, via the bridge);
7. ``shape_keys``: the Armature modifier and the shape keys (bulk, via the bridge);
8. ``params``: the parameter collections on ``Object.atlas`` and flags;
9. ``drivers``: the driver plan (shape keys reading the Key's parameter mirror);
10. ``stage``: the identity stage (hidden object sharing the body's mesh + the body's first modifier);
11. ``correctives``: the corrective flag and the live-corrective sink (helper + Geometry Nodes);
12. ``finish``: the initial parameters applied (mirror, bone channels), selection and active object.

**Transaction.** :func:`build_character` records what exists before it starts (every datablock of
the kinds a build creates, the selection, the active object and its mode). If any stage fails, it
removes everything the build added — objects, meshes, armatures, actions, node groups, materials
— restores selection, active object and mode, and raises: a typed :class:`AtlasError` as is, any
other exception as :class:`BuildError` naming the stage (the original chained). The scene is then
exactly as it was; tests inject a failure after each stage.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Matrix

from .. import character
from ..bridge import armature_io, mesh_io
from ..core import Params
from ..core import driverplan as dp
from ..core import rigplan as rp
from ..core.errors import AtlasError, AtlasModelError
from ..core.identity import RIG_VERSION
from ..core.kinds import KeyKind, Role
from ..drivers import migrate
from ..drivers import native as drivers_native
from ..drivers import stage as identity_stage
from ..drivers.correctives import sink as corrective_sink
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["SKIN_MATERIAL", "STAGES", "BuildError", "BuildReport", "build_character", "rebuild_drivers"]

SKIN_MATERIAL = "ATLAS_skin"
ROLL_TOLERANCE = 5e-7  # rad: rest-roll error above which a compensating Edit-mode pass runs
MAX_ROLL_PASSES = 2
SKIN_COLOR = (0.87, 0.60, 0.47, 1.0)
#: the bpy.data collections a build may add to (everything new in them is removed on failure)
CREATED_KINDS = ("objects", "meshes", "armatures", "actions", "node_groups", "materials")


class BuildError(AtlasError):
    """Building a character failed at a stage; the scene was left as it was."""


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


def _edit_bones(context, rig, plan: rp.RigPlan, view_layer) -> float:
    """Every bone of the plan in one Edit-mode pass (``bridge.armature_io.create_bones``: exact rest
    frames, Blender's roll imprecision near -Y compensated up to :data:`ROLL_TOLERANCE` in at most
    :data:`MAX_ROLL_PASSES` extra passes); returns the worst remaining rest-roll error."""
    arm = rig.data
    colls = {name: arm.collections.new(name) for name in plan.collections}

    def configure(k: int, eb) -> None:
        b = plan.bones[k]
        eb.use_connect = b.use_connect
        eb.inherit_scale = b.inherit_scale
        eb.use_deform = b.use_deform
        eb.use_local_location = b.use_local_location
        colls[b.collection].assign(eb)

    err = armature_io.create_bones(
        context,
        rig,
        view_layer,
        [b.name for b in plan.bones],
        np.array([b.parent_index for b in plan.bones], dtype=np.int64),
        np.array([b.matrix for b in plan.bones], dtype=np.float64),
        np.array([b.length for b in plan.bones], dtype=np.float64),
        tolerance=ROLL_TOLERANCE,
        max_passes=MAX_ROLL_PASSES,
        configure=configure,
    )
    for coll in colls.values():  # empty collections are noise
        if not coll.bones:
            arm.collections.remove(coll)
    return err


def _fill_params(rig, model, plan: rp.RigPlan, model_path: str) -> None:
    a = rig.atlas
    lay = plan.layout
    a.role = Role.RIG
    a.rig_version = RIG_VERSION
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


@dataclass
class _Build:
    """Inputs of one build and what the stages have made so far."""

    context: bpy.types.Context
    model: object
    model_path: str
    name: str
    params: Params | None
    scene: bpy.types.Scene
    view_layer: bpy.types.ViewLayer
    collection: bpy.types.Collection
    report: BuildReport
    plan: rp.RigPlan | None = None
    dplan: dp.DriverPlan | None = None
    rig: bpy.types.Object | None = None
    body: bpy.types.Object | None = None
    num_drivers: int = 0


def _stage_plan(b: _Build) -> None:
    b.plan = rp.plan_rig(b.model, b.name)
    problems = rp.name_problems(b.plan)
    if problems:
        raise AtlasModelError(
            f"model '{b.model.name}' cannot be built in Blender: "
            + "; ".join(problems[:5])
            + (f" (and {len(problems) - 5} more)" if len(problems) > 5 else "")
        )
    b.dplan = dp.plan_drivers(b.model, b.plan.mesh)


def _stage_armature(b: _Build) -> None:
    arm = bpy.data.armatures.new(f"{b.name}_armature")
    arm.display_type = "OCTAHEDRAL"
    rig = bpy.data.objects.new(b.name, arm)
    rig.rotation_mode = "XYZ"
    rig.show_in_front = True
    b.collection.objects.link(rig)
    b.view_layer.update()  # make the new base known to the view layer (mode_set needs it)
    b.rig = rig


def _stage_edit_bones(b: _Build) -> None:
    # one Edit-mode pass, plus a roll-compensation pass when Blender's precision needs it
    b.report.rest_roll_error = _edit_bones(b.context, b.rig, b.plan, b.view_layer)


def _stage_pose(b: _Build) -> None:
    armature_io.set_rotation_mode(b.rig, "XYZ")
    migrate.set_channel_locks(b.rig, b.model)  # the planned channels carry the skeleton


def _stage_mesh(b: _Build) -> None:
    sizes, corners, uvs = rp.mesh_topology(b.model)
    me = mesh_io.create_mesh(b.plan.mesh.name, b.model.template, sizes, corners, uvs, smooth=b.plan.mesh.smooth)
    me.materials.append(_skin_material())
    body = bpy.data.objects.new(b.plan.mesh.name, me)
    b.collection.objects.link(body)
    body.parent = b.rig
    body.matrix_parent_inverse = Matrix.Identity(4)
    body.atlas.role = Role.BODY
    b.body = body


def _stage_vertex_groups(b: _Build) -> None:
    mesh_io.set_vertex_groups(b.body, b.plan.mesh.vertex_groups, rp.vertex_group_weights(b.model))


def _stage_shape_keys(b: _Build) -> None:
    for mod_spec in b.plan.mesh.modifiers:
        mod = b.body.modifiers.new(mod_spec.name, mod_spec.type)
        mod.object = b.rig
        for k, v in mod_spec.settings.items():
            setattr(mod, k, v)
    empty = (KeyKind.BASIS, KeyKind.CORRECTIVE)  # Basis = the template; the corrective key starts at zero
    mesh_io.add_shape_keys(
        b.body,
        b.plan.mesh.shape_keys,
        lambda spec: None if spec.kind in empty else rp.shape_key_coordinates(b.model, spec),
    )


def _stage_params(b: _Build) -> None:
    _fill_params(b.rig, b.model, b.plan, b.model_path)
    b.rig.atlas.body = b.body


def _stage_drivers(b: _Build) -> None:
    b.num_drivers = len(drivers_native.apply_plan(b.dplan, b.rig, b.body.data.shape_keys))


def _stage_stage(b: _Build) -> None:
    identity_stage.ensure(b.rig)


def _stage_correctives(b: _Build) -> None:
    character.apply_corrective_flag(b.rig)
    if b.model.has_correctives:  # helper object + Geometry Nodes modifier
        corrective_sink.ensure(b.rig)


def _stage_finish(b: _Build) -> None:
    if b.params is not None:
        character.set_params(b.rig, b.params, b.model)
    character.apply_identity(b.rig, b.model, force=True)  # the mean skeleton's channels are not zero
    b.rig.update_tag()
    for o in b.view_layer.objects.selected:
        o.select_set(False)
    b.rig.select_set(True)
    b.view_layer.objects.active = b.rig


#: (name, function) of every build stage, in order (the names are the ``BuildReport.timings`` keys)
STAGES: tuple[tuple[str, Callable[[_Build], None]], ...] = (
    ("plan", _stage_plan),
    ("armature", _stage_armature),
    ("edit_bones", _stage_edit_bones),
    ("pose", _stage_pose),
    ("mesh", _stage_mesh),
    ("vertex_groups", _stage_vertex_groups),
    ("shape_keys", _stage_shape_keys),
    ("params", _stage_params),
    ("drivers", _stage_drivers),
    ("stage", _stage_stage),
    ("correctives", _stage_correctives),
    ("finish", _stage_finish),
)


@dataclass
class _Snapshot:
    """What a failed build must restore: the datablocks that existed, selection, active object, mode."""

    ids: dict[str, set[int]]
    selected: list[str]
    active: str | None
    mode: str

    @classmethod
    def take(cls, view_layer) -> _Snapshot:
        active = view_layer.objects.active
        return cls(
            ids={kind: {d.session_uid for d in getattr(bpy.data, kind)} for kind in CREATED_KINDS},
            selected=[o.name for o in view_layer.objects.selected],
            active=active.name if active is not None else None,
            mode=active.mode if active is not None else "OBJECT",
        )

    def rollback(self, context, view_layer) -> int:
        """Remove every datablock added since the snapshot; restore selection, active object, mode."""
        for obj in list(bpy.data.objects):
            if obj.session_uid not in self.ids["objects"] and obj.mode != "OBJECT":
                _mode_set(context, obj, view_layer, "OBJECT")  # never remove an object in Edit mode
        removed = 0
        for kind in CREATED_KINDS:  # objects first: their data loses its users
            coll = getattr(bpy.data, kind)
            for d in [d for d in coll if d.session_uid not in self.ids[kind]]:
                coll.remove(d)
                removed += 1
        view_layer.update()  # drop the removed objects' bases
        objs = view_layer.objects
        for o in objs:
            o.select_set(o.name in self.selected)
        active = objs.get(self.active) if self.active else None
        objs.active = active
        if active is not None and self.mode != "OBJECT" and active.mode != self.mode:
            try:
                _mode_set(context, active, view_layer, self.mode)
            except RuntimeError:  # e.g. the mode needs a window: the data is intact, only the mode differs
                log.warning("could not return '%s' to %s mode after a failed build", active.name, self.mode)
        return removed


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
    """Create a character (armature + body mesh) in ``collection`` (default: the view layer's active
    collection) and return the armature object, selected and active. All or nothing: on failure the
    scene is left as it was (see the module docstring) and the error is raised."""
    report = report if report is not None else BuildReport()
    scene = scene or context.scene
    view_layer = context.view_layer if scene == context.scene else scene.view_layers[0]
    if collection is None:
        collection = view_layer.active_layer_collection.collection if view_layer is not None else scene.collection
    snapshot = _Snapshot.take(view_layer)
    _ensure_object_mode(context)
    b = _Build(context, model, model_path, name, params, scene, view_layer, collection, report)
    stage = ""
    try:
        for stage, run in STAGES:
            t = time.perf_counter()
            run(b)
            report.timings[stage] = report.timings.get(stage, 0.0) + time.perf_counter() - t
    except Exception as exc:
        removed = snapshot.rollback(context, view_layer)
        log.info("build of '%s' failed at stage '%s'; removed %d new datablocks", name, stage, removed)
        if isinstance(exc, AtlasError):
            raise
        raise BuildError(
            f"building '{name}' failed at stage '{stage}' ({type(exc).__name__}: {exc}); the scene was left as it was"
        ) from exc
    rig = b.rig
    report.num_bones = len(b.plan.bones)
    report.num_vertices = model.num_vertices
    report.num_shape_keys = len(b.plan.mesh.shape_keys)
    report.num_drivers = b.num_drivers
    report.num_vertex_groups = len(b.plan.mesh.vertex_groups)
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
    n = drivers_native.install(rig, model, body.data.shape_keys if body is not None else None)
    if a.rig_version < RIG_VERSION:
        migrate.migrate(rig)  # a character saved by an older add-on gets this version's layout too
    a.fingerprint = rp.rig_fingerprint(model)
    a.model_name = model.name
    rig.update_tag()
    return n
