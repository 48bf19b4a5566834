"""Where the live corrective offsets are written (the "sink").

**Nodes sink (default, fast).** Each character owns a hidden helper mesh object
(``ATLAS_correctives.<rig>``, V loose vertices, no faces) whose float-vector point attribute
``atlas_corrective`` holds the rest-space offsets. The body's first modifier is a Geometry Nodes
modifier (shared node group *ATLAS Pose Correctives*) that adds the helper's attribute, by vertex
index, to the body's positions — after shape keys, before the Armature modifier, exactly where the
paper adds B^p(θ). Writing the offsets then re-copies only the small helper mesh on evaluation
(measured on the default body: +0.1 ms per update), whereas rewriting a shape key makes Blender
re-copy the whole Key datablock (102 keys × 13.7k vertices: +2.5 ms).

**Key sink (fallback).** The body's ``ATLAS_corrective`` shape key (value 1, locked). Used when a
character has no valid helper (a model built before this sink existed, a helper deleted or shared
by a Shift+D duplicate) until :func:`ensure` repairs it; also the format bakes and exports rely on.

Only :mod:`atlas_addon.drivers.correctives.evaluator` writes through this module; the bulk
reads and writes themselves are in :mod:`atlas_addon.bridge.corrective_io`.
"""

from __future__ import annotations

import bpy
import numpy as np

from ... import character
from ...bridge import corrective_io as cio
from ...core import naming
from ...core.identity import MIRROR_PROPERTIES
from ...core.kinds import Role
from ...log import get_logger
from .. import node_groups, stage

log = get_logger(__name__)

NODE_GROUP = "ATLAS Pose Correctives"
MODIFIER = "ATLAS Pose Correctives"
ATTRIBUTE = "atlas_corrective"
HELPER_PREFIX = "ATLAS_correctives."
_GROUP_VERSION = 1


def node_group() -> bpy.types.NodeTree:
    """The shared node group (created once per file): position += helper attribute[index]."""

    def build(n, link, gin, gout, info):
        attr = n.new("GeometryNodeInputNamedAttribute")
        attr.data_type = "FLOAT_VECTOR"
        attr.inputs["Name"].default_value = ATTRIBUTE
        sample = n.new("GeometryNodeSampleIndex")
        sample.data_type = "FLOAT_VECTOR"
        sample.domain = "POINT"
        index = n.new("GeometryNodeInputIndex")
        setpos = n.new("GeometryNodeSetPosition")
        link(info.outputs["Geometry"], sample.inputs["Geometry"])
        link(attr.outputs["Attribute"], sample.inputs[1])
        link(index.outputs[0], sample.inputs["Index"])
        link(gin.outputs["Geometry"], setpos.inputs["Geometry"])
        link(sample.outputs[0], setpos.inputs["Offset"])
        link(setpos.outputs[0], gout.inputs[0])
        return [attr, index, sample, setpos]

    return node_groups.object_input_group(
        NODE_GROUP,
        _GROUP_VERSION,
        "Offsets",
        "Helper object whose 'atlas_corrective' point attribute holds the offsets",
        build,
    )


def input_identifier(ng) -> str:
    return node_groups.input_identifier(ng, "Offsets")


def modifier(body):
    return body.modifiers.get(MODIFIER)


def helper_problem(rig, body=None) -> str | None:
    """Why the character has no working nodes sink (None if it has one). ``"foreign"`` means the
    helper belongs to another character (a Shift+D copy: expected, repaired quietly); anything else
    is a corrupted or missing piece, described for the user."""
    helper = rig.atlas.corrective_helper
    if helper is None:
        return "it has no corrective helper"
    if helper.type != "MESH":
        return f"its corrective helper '{helper.name}' is not a mesh"
    if helper.parent != rig:
        return "foreign"
    if body is None:
        body = character.body_of(rig)
    if body is None:
        return "it has no body mesh"
    if len(helper.data.vertices) != len(body.data.vertices):
        return (
            f"its corrective helper '{helper.name}' has {len(helper.data.vertices)} vertices, "
            f"the body {len(body.data.vertices)}"
        )
    mod = modifier(body)
    if mod is None or mod.node_group is None:
        return f"the body has no '{MODIFIER}' modifier"
    try:
        if mod[input_identifier(mod.node_group)] is not helper:
            return f"the body's '{MODIFIER}' modifier reads another object"
    except (KeyError, RuntimeError):
        return f"the body's '{MODIFIER}' modifier has no Offsets input"
    if ATTRIBUTE not in helper.data.attributes:
        return f"its corrective helper '{helper.name}' has no '{ATTRIBUTE}' attribute"
    return None


def helper_of(rig, body=None):
    """The character's own helper object, or None (missing, wrong size, or not this rig's)."""
    return rig.atlas.corrective_helper if helper_problem(rig, body) is None else None


def ensure(rig) -> bool:
    """Create or repair the nodes sink of a character (not inside depsgraph handlers). True if the
    character has a working nodes sink afterwards."""

    body = character.body_of(rig)
    if body is None or not rig.atlas.has_correctives:
        return False
    if helper_of(rig, body) is not None:
        zero_shape_key(body)
        return True
    V = len(body.data.vertices)
    helper = rig.atlas.corrective_helper
    if helper is None or helper.parent != rig or helper.type != "MESH":
        me = bpy.data.meshes.new(f"{HELPER_PREFIX}{rig.name}")
        helper = bpy.data.objects.new(f"{HELPER_PREFIX}{rig.name}", me)
        for coll in body.users_collection or (bpy.context.scene.collection,):
            coll.objects.link(helper)
        helper.parent = rig
    me = helper.data
    if len(me.vertices) != V:
        me.clear_geometry()
        me.vertices.add(V)
    if ATTRIBUTE not in me.attributes:
        me.attributes.new(ATTRIBUTE, "FLOAT_VECTOR", "POINT")
    cio.write_point_vectors(me, ATTRIBUTE, np.zeros(V * 3, dtype=np.float32))
    me.update()
    helper.hide_viewport = True
    helper.hide_render = True
    helper.hide_select = True
    helper.atlas.role = Role.HELPER
    rig.atlas.corrective_helper = helper
    ng = node_group()
    mod = modifier(body)
    if mod is None:
        mod = body.modifiers.new(MODIFIER, "NODES")
    mod.node_group = ng
    mod[input_identifier(ng)] = helper
    mod.show_in_editmode = False
    mods = list(body.modifiers)
    idx = mods.index(mod)
    first = mods.index(body.modifiers[stage.MODIFIER]) + 1 if stage.MODIFIER in body.modifiers else 0
    want = first if idx >= first else first - 1  # right after the identity modifier: offsets are in rest space
    if idx != want:
        body.modifiers.move(idx, want)
    zero_shape_key(body)  # the shape-key sink is idle while the nodes sink works
    body.update_tag()
    return True


def zero_shape_key(body) -> None:
    key = body.data.shape_keys
    if key is not None and naming.CORRECTIVE_KEY in key.key_blocks and naming.BASIS_KEY in key.key_blocks:
        basis = cio.read_key_coordinates(key.key_blocks[naming.BASIS_KEY])
        cio.write_key_coordinates(key, key.key_blocks[naming.CORRECTIVE_KEY], basis)


def write_nodes(helper, flat: np.ndarray) -> None:
    cio.write_point_vectors(helper.data, ATTRIBUTE, flat)


def read_nodes(helper) -> np.ndarray:
    return cio.read_point_vectors(helper.data, ATTRIBUTE).reshape(-1, 3)


def remove(rig) -> None:
    """Delete a character's helper object and modifier (e.g. before rebuilding)."""

    body = character.body_of(rig)
    if body is not None and modifier(body) is not None:
        body.modifiers.remove(modifier(body))
    helper = rig.atlas.corrective_helper
    if helper is not None and helper.parent == rig:
        me = helper.data
        bpy.data.objects.remove(helper)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)
    rig.atlas.corrective_helper = None


_V1 = "atlas_attributes"  # the Key property of version-1 bodies


def _is_helper(obj) -> bool:
    """A corrective helper object (role HELPER; files from before the role: the name and attribute)."""
    if obj.type != "MESH":
        return False
    if obj.atlas.role == Role.HELPER:
        return True
    return obj.name.startswith(HELPER_PREFIX) and ATTRIBUTE in obj.data.attributes and not obj.data.polygons


def orphan_helpers() -> list:
    """Helper objects whose character is gone (deleted, or no longer pointing at them)."""
    out = []
    for obj in bpy.data.objects:
        if not _is_helper(obj):
            continue
        owner = obj.parent
        if owner is None or not character.is_rig(owner) or owner.atlas.corrective_helper != obj:
            out.append(obj)
    return out


def remove_orphans() -> int:
    """Delete orphaned helper and identity-stage objects and every zero-user helper or body mesh the
    add-on made (bodies carry the parameter mirror on their Key; version-1 bodies
    the ``atlas_attributes`` property). Not for depsgraph handlers. Returns the number of datablocks removed."""
    removed = 0
    for obj in orphan_helpers() + stage.orphan_stages():
        bpy.data.objects.remove(obj)
        removed += 1
    for me in list(bpy.data.meshes):
        if me.users or me.use_fake_user:
            continue
        key = me.shape_keys
        ours_body = key is not None and any(p in key for p in (*MIRROR_PROPERTIES.values(), _V1))
        ours_helper = me.name.startswith(HELPER_PREFIX) and ATTRIBUTE in me.attributes
        if ours_body or ours_helper:
            bpy.data.meshes.remove(me)
            removed += 1
    if removed:
        log.info("removed %d datablocks left behind by deleted ATLAS characters", removed)
    return removed
