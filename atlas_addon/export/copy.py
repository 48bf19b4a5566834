"""The export copy: a plain skinned character built from an :class:`ExportPlan` in a private scene.

The copy is what Blender's exporters see, so it holds only what engines read: an armature whose
rest is the shaped skeleton (quaternion pose channels, no drivers, no constraints), a mesh whose
vertices are the bind mesh with vertex groups, one Armature modifier and shape keys for the morph
targets (values set or keyframed, never driven), and keyframed actions for an animation. It lives
in its own scene (so the user's scene, selection, visibility and frame are never involved) and
:func:`remove` deletes every datablock it created, leaving ``bpy.data`` as it was.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np
from mathutils import Matrix

from ..bridge import anim_io, armature_io, mesh_io
from ..core import export_plan as ep
from ..core import rigplan as rp
from ..core.kinds import KeyKind
from ..core.naming import BASIS_KEY
from ..core.ranges import EXPRESSION_RANGE, SHAPE_RANGE
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["ExportCopy", "build", "remove"]

SCENE_NAME = "ATLAS_export"


@dataclass
class ExportCopy:
    scene: bpy.types.Scene
    rig: bpy.types.Object
    body: bpy.types.Object
    created: list = field(default_factory=list)  # every datablock created (removed by :func:`remove`)
    rest_roll_error: float = 0.0

    @property
    def view_layer(self):
        return self.scene.view_layers[0]


def _shape_key_specs(plan: ep.ExportPlan) -> list[rp.ShapeKeySpec]:
    specs = [rp.ShapeKeySpec(BASIS_KEY, KeyKind.BASIS, -1, 0.0, 1.0)]
    w = plan.weights
    for k, t in enumerate(plan.targets):
        lo = float(min(0.0, w[:, k].min(initial=0.0)))
        hi = float(max(1.0, w[:, k].max(initial=0.0)))
        if t.kind == "shape":
            lo, hi = SHAPE_RANGE
        elif t.kind == "expression":
            lo, hi = min(lo, EXPRESSION_RANGE[0]), max(hi, EXPRESSION_RANGE[1])
        specs.append(rp.ShapeKeySpec(t.name, KeyKind(t.kind), k, lo, hi, value=float(w[0, k])))
    return specs


def build(
    context,
    plan: ep.ExportPlan,
    model,
    names: tuple[str, str, str, str],
    materials=(),
    parent_mesh: bool = True,
    fps: tuple[int, float] = (24, 1.0),
) -> ExportCopy:
    """Build the copy; ``names`` = (armature object, body object, armature data, mesh data).
    On any error everything created so far is removed before re-raising."""
    rig_name, body_name, arm_name, mesh_name = names
    created: list = []
    try:
        scene = bpy.data.scenes.new(SCENE_NAME)
        created.append(scene)
        scene.render.fps, scene.render.fps_base = int(fps[0]), float(fps[1])
        scene.frame_start, scene.frame_end = plan.frames[0], plan.frames[-1]
        scene.frame_current = plan.frames[0]
        view_layer = scene.view_layers[0]

        arm = bpy.data.armatures.new(arm_name)
        created.append(arm)
        arm.display_type = "OCTAHEDRAL"
        rig = bpy.data.objects.new(rig_name, arm)
        created.append(rig)
        scene.collection.objects.link(rig)
        view_layer.update()
        sk = plan.skeleton
        with context.temp_override(scene=scene, view_layer=view_layer):
            roll = armature_io.create_bones(bpy.context, rig, view_layer, sk.names, sk.parents, sk.matrices, sk.lengths)
        order = armature_io.bone_order(rig, sk.names)

        sizes, corners, uvs = plan.topology
        me = mesh_io.create_mesh(mesh_name, plan.bind_vertices, sizes, corners, uvs, smooth=True)
        created.append(me)
        for mat in materials:
            me.materials.append(mat)
        body = bpy.data.objects.new(body_name, me)
        created.append(body)
        scene.collection.objects.link(body)
        if parent_mesh:
            body.parent = rig
            body.matrix_parent_inverse = Matrix.Identity(4)
        mesh_io.set_vertex_groups(body, sk.names, _vertex_weights(plan))
        mod = body.modifiers.new("Armature", "ARMATURE")
        mod.object = rig
        mod.use_vertex_groups = True
        mod.use_bone_envelopes = False
        mod.use_deform_preserve_volume = False
        if plan.targets:
            targets = {t.name: t for t in plan.targets}
            bind = plan.bind_vertices

            def coords(spec):
                t = targets.get(spec.name)
                if t is None:
                    return None
                x = bind.copy()
                x[t.indices] += t.deltas
                return x

            mesh_io.add_shape_keys(body, _shape_key_specs(plan), coords)
            created.append(me.shape_keys)

        q_wxyz = np.roll(plan.rotations, 1, axis=-1)  # xyzw -> wxyz (Blender)
        armature_io.write_pose_channels(rig, order, q_wxyz[0], plan.locations[0])
        if plan.animated:
            created += _animate(plan, rig, body, order, q_wxyz)
        rig.update_tag()
        view_layer.update()
        return ExportCopy(scene=scene, rig=rig, body=body, created=created, rest_roll_error=roll)
    except BaseException:
        _remove_all(created)
        raise


def _vertex_weights(plan: ep.ExportPlan) -> list[tuple[np.ndarray, np.ndarray]]:
    idx, w = plan.skin_indices, plan.skin_weights
    mask = w > 0
    verts = np.nonzero(mask)[0]
    joints = idx[mask]
    weights = w[mask]
    order = np.argsort(joints, kind="stable")
    verts, joints, weights = verts[order], joints[order], weights[order]
    bounds = np.searchsorted(joints, np.arange(len(plan.skeleton.names) + 1))
    return [(verts[bounds[j] : bounds[j + 1]], weights[bounds[j] : bounds[j + 1]]) for j in range(bounds.size - 1)]


def _animate(plan: ep.ExportPlan, rig, body, order: np.ndarray, q_wxyz: np.ndarray) -> list:
    """Keyframe the sampled frames: every bone's quaternion, the roots' locations, morph weights."""
    frames = np.asarray(plan.frames, dtype=np.float64)
    created = []
    act, slot, fcs = anim_io.new_action(rig, f"{rig.name}_action")
    created.append(act)
    anim_io.assign_action(rig, act, slot)
    sk = plan.skeleton
    for j, name in enumerate(sk.names):
        path = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        for c in range(4):
            anim_io.write_fcurve(fcs, f"{path}.rotation_quaternion", c, frames, q_wxyz[:, j, c], group=name)
        if sk.parents[j] < 0:
            for c in range(3):
                anim_io.write_fcurve(fcs, f"{path}.location", c, frames, plan.locations[:, j, c], group=name)
    key = body.data.shape_keys
    if key is None or not plan.targets:
        return created
    kact, kslot, kfcs = anim_io.new_action(key, f"{body.name}_morphs")
    created.append(kact)
    anim_io.assign_action(key, kact, kslot)
    sched = plan.schedule
    corr = [k for k, t in enumerate(plan.targets) if t.kind == "corrective"]
    for k, t in enumerate(plan.targets):
        path = f'key_blocks["{bpy.utils.escape_identifier(t.name)}"].value'
        if k in corr and sched is not None:  # the bake's layout: 1 on own frames, 0 next to them
            marks = sched.keyframes(corr.index(k))
            anim_io.write_fcurve(kfcs, path, 0, np.array([f for f, _ in marks]), np.array([v for _, v in marks]))
        else:
            w = plan.weights[:, k]
            if np.all(w == w[0]):
                key.key_blocks[t.name].value = float(w[0])  # constant: set, not keyed
                continue
            anim_io.write_fcurve(kfcs, path, 0, frames, w)
    return created


def _remove_all(created: list) -> None:
    """Remove datablocks in reverse creation order (objects before their data)."""
    for db in reversed(created):
        try:
            if isinstance(db, bpy.types.Scene):
                bpy.data.scenes.remove(db)
            elif isinstance(db, bpy.types.Object):
                bpy.data.objects.remove(db)
            elif isinstance(db, bpy.types.Armature):
                bpy.data.armatures.remove(db)
            elif isinstance(db, bpy.types.Mesh):
                bpy.data.meshes.remove(db)
            elif isinstance(db, bpy.types.Action):
                bpy.data.actions.remove(db)
            elif isinstance(db, bpy.types.Key):
                pass  # a mesh's Key goes with its mesh
        except ReferenceError:  # already gone with its owner
            pass


def remove(copy: ExportCopy) -> None:
    _remove_all(copy.created)
    copy.created.clear()
