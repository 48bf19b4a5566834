"""The identity stage: where a character's shape keys are blended, once per identity change.

Blender caches nothing inside a modifier stack: a mesh with shape keys and an Armature modifier
re-blends every non-zero key on every evaluation, and a pose change re-evaluates the body. So the
blend happens on another object whose evaluation Blender keeps across pose changes:

* the **stage** is a hidden object (``ATLAS_identity.<rig>``, role STAGE, parented to the rig, not
  selectable, not rendered) that **shares the body's mesh datablock**, hence its Key (shape keys,
  their drivers, the parameter mirror), and has no modifiers. Its evaluated mesh is the identity
  surface X̃; it is re-evaluated only when the Key (or the mesh) changes.
* the body's **first modifier** *ATLAS Identity* (Geometry Nodes, shared node group) replaces the
  body's geometry with the stage's evaluated geometry (*Object Info*, original space); the live
  corrective modifier and the Armature modifier follow. The body itself evaluates only its Basis
  (``show_only_shape_key`` with the Basis active): its own key blend would be replaced anyway.

An artist still sees and keys the shape keys on the body (they are the body mesh's keys), and the
evaluated body is unchanged if the pin is turned off (only slower). If the stage is missing or is
another character's (a Shift+D copy points at the original's stage), :func:`fall_back` disconnects
it and lets the body blend its own keys (exact, slower) until :func:`ensure` gives the character
its own stage; the node group outputs the body's own geometry whenever the stage gives none.
"""

from __future__ import annotations

import bpy
from mathutils import Matrix

from .. import character
from ..core.kinds import Role
from ..log import get_logger
from . import node_groups

log = get_logger(__name__)

__all__ = [
    "MODIFIER",
    "NODE_GROUP",
    "PREFIX",
    "ensure",
    "fall_back",
    "input_identifier",
    "modifier",
    "node_group",
    "orphan_stages",
    "remove",
    "stage_of",
    "stage_problem",
]

NODE_GROUP = "ATLAS Identity"
MODIFIER = "ATLAS Identity"
PREFIX = "ATLAS_identity."
_GROUP_VERSION = 1


def node_group() -> bpy.types.NodeTree:
    """The shared node group (created once per file): the stage's geometry, else the input."""

    def build(n, link, gin, gout, info):
        info.transform_space = "ORIGINAL"  # the stage's own (= the body's) space, whatever its transform
        size = n.new("GeometryNodeAttributeDomainSize")
        size.component = "MESH"
        has = n.new("FunctionNodeCompare")
        has.data_type = "INT"
        has.operation = "GREATER_THAN"
        switch = n.new("GeometryNodeSwitch")
        switch.input_type = "GEOMETRY"
        link(info.outputs["Geometry"], size.inputs["Geometry"])
        link(size.outputs["Point Count"], has.inputs[2])  # A (the INT inputs of the compare node)
        has.inputs[3].default_value = 0  # B
        link(has.outputs["Result"], switch.inputs["Switch"])
        link(gin.outputs["Geometry"], switch.inputs["False"])
        link(info.outputs["Geometry"], switch.inputs["True"])
        link(switch.outputs[0], gout.inputs[0])
        return [size, has, switch]

    return node_groups.object_input_group(
        NODE_GROUP,
        _GROUP_VERSION,
        "Stage",
        "The character's identity stage: its evaluated mesh is the shaped rest surface",
        build,
    )


def input_identifier(ng) -> str:
    return node_groups.input_identifier(ng, "Stage")


def modifier(body):
    return body.modifiers.get(MODIFIER)


def _modifier_target(mod):
    if mod is None or mod.node_group is None:
        return None
    try:
        return mod[input_identifier(mod.node_group)]
    except (KeyError, RuntimeError):
        return None


def stage_problem(rig, body=None) -> str | None:
    """Why a character does not use its own identity stage (None = it does). ``"foreign"``: its
    stage pointer names another character's stage (a Shift+D copy before its repair)."""
    if body is None:
        body = character.body_of(rig)
    if body is None:
        return "it has no body mesh"
    stage = rig.atlas.identity_stage
    if stage is None:
        return "it has no identity stage"
    if stage.type != "MESH" or stage.parent != rig:
        return "foreign" if stage.parent is not None and character.is_rig(stage.parent) else "its stage is not its own"
    if stage.data != body.data:
        return f"its identity stage '{stage.name}' does not share the body's mesh"
    mod = modifier(body)
    if mod is None:
        return f"the body has no '{MODIFIER}' modifier"
    if _modifier_target(mod) != stage:
        return f"the body's '{MODIFIER}' modifier reads another object"
    return None


def stage_of(rig, body=None):
    """The character's own working stage, or None."""
    return rig.atlas.identity_stage if stage_problem(rig, body) is None else None


def fall_back(body) -> bool:
    """Stop reading a stage that is not the character's (cheap; allowed in handlers): the body then
    blends its own shape keys (exact, slower). True if anything changed."""
    changed = False
    mod = modifier(body)
    if mod is not None and _modifier_target(mod) is not None:
        mod[input_identifier(mod.node_group)] = None
        changed = True
    if body.show_only_shape_key:
        body.show_only_shape_key = False
        changed = True
    if changed:
        body.update_tag()
    return changed


def ensure(rig) -> bool:
    """Create or repair the identity stage of a character (not inside depsgraph handlers). True if
    the character reads its own stage afterwards."""
    body = character.body_of(rig)
    if body is None or body.data.shape_keys is None:
        return False
    stage = rig.atlas.identity_stage
    if stage is None or stage.parent != rig or stage.type != "MESH":
        name = f"{PREFIX}{rig.name}"
        stage = bpy.data.objects.new(name, body.data)
        for coll in body.users_collection or (bpy.context.scene.collection,):
            coll.objects.link(stage)
        stage.parent = rig
        stage.matrix_parent_inverse = Matrix.Identity(4)
    if stage.data != body.data:
        stage.data = body.data
    for mod in list(stage.modifiers):  # the stage is the shaped rest surface: nothing deforms it
        stage.modifiers.remove(mod)
    stage.hide_viewport = True
    stage.hide_render = True
    stage.hide_select = True
    stage.show_only_shape_key = False
    stage.atlas.role = Role.STAGE
    rig.atlas.identity_stage = stage
    ng = node_group()
    mod = modifier(body)
    if mod is None:
        mod = body.modifiers.new(MODIFIER, "NODES")
    mod.node_group = ng
    mod[input_identifier(ng)] = stage
    mod.show_in_editmode = False
    idx = list(body.modifiers).index(mod)
    if idx != 0:
        body.modifiers.move(idx, 0)  # first: everything after it works on the shaped rest surface
    body.show_only_shape_key = True  # the body evaluates its Basis only; the stage blends the keys
    body.active_shape_key_index = 0
    body.update_tag()
    return True


def remove(rig) -> None:
    """Delete a character's stage object and modifier (the body blends its own keys again)."""
    body = character.body_of(rig)
    if body is not None:
        mod = modifier(body)
        if mod is not None:
            body.modifiers.remove(mod)
        body.show_only_shape_key = False
    stage = rig.atlas.identity_stage
    if stage is not None and stage.parent == rig:
        bpy.data.objects.remove(stage)
    rig.atlas.identity_stage = None


def orphan_stages() -> list:
    """Stage objects whose character is gone or no longer points at them (the mesh stays: it is the
    body's, or is removed with the body's other data once nothing uses it)."""
    out = []
    for obj in bpy.data.objects:
        if obj.type != "MESH" or obj.atlas.role != Role.STAGE:
            continue
        owner = obj.parent
        if owner is None or not character.is_rig(owner) or owner.atlas.identity_stage != obj:
            out.append(obj)
    return out
