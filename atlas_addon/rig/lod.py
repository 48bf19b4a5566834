"""Switch a character's body mesh between the full mesh and the model's levels of detail.

The body object stays (its modifiers, material slots, parenting, role and name); its mesh datablock
is replaced by one built from :func:`atlas_addon.core.lod.lod_mesh`: polygons and UVs, vertex
groups (blended skin weights, ≤ 8 per vertex), the same shape keys (Basis, every surface component,
every expression and the corrective key, all mapped through the LOD's barycentric map) and the
same drivers with the Key's parameter mirror (re-applied from the driver plan onto the new Key);
the identity stage shares the new mesh. The live-corrective evaluator maps the offsets onto the
LOD (``drivers.correctives.evaluator``), and exporters see the LOD mesh as the body. The old mesh
datablock is removed when nothing else uses it.

A failed switch leaves the character as it was (the new mesh is built completely before the swap).
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import character
from ..bridge import mesh_io
from ..core import lod as core_lod
from ..core import rigplan as rp
from ..core.errors import AtlasError
from ..drivers import native as drivers_native
from ..drivers import stage as identity_stage
from ..drivers.correctives import evaluator
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["build_mesh", "set_lod"]


def _shape_key_coordinates(model, lod: core_lod.LodMesh, spec) -> np.ndarray | None:
    if spec.kind in ("basis", "corrective"):
        return None
    full = rp.shape_key_coordinates(model, spec)
    return lod.map(full.astype(np.float64)).astype(np.float32) if lod.index is not None else full


def build_mesh(model, name: str, lod_name: str, materials=()) -> bpy.types.Mesh:
    """A new mesh datablock (geometry, UVs, smooth shading) of one level of detail."""
    lod = core_lod.lod_mesh(model, lod_name)
    me = mesh_io.create_mesh(name, lod.template, lod.sizes, lod.corners, lod.uvs, smooth=True)
    for m in materials:
        me.materials.append(m)
    return me


def set_lod(rig, name: str | None) -> str:
    """Give the character's body the level of detail ``name`` (None/""/"full" = the full mesh).
    Returns the LOD name now in use ("" = full). Raises AtlasError."""
    model = character.model_for(rig)
    try:
        target = core_lod.normalize_name(model, name)
    except ValueError as exc:
        raise AtlasError(str(exc)) from None
    body = character.body_of(rig)
    if body is None:
        raise AtlasError(f"'{rig.name}' has no body mesh")
    if rig.atlas.lod == target and len(body.data.vertices) == core_lod.lod_mesh(model, target).num_vertices:
        return target
    if rig.atlas.correctives_baked:
        raise AtlasError("clear the baked correctives before switching the level of detail")
    lod = core_lod.lod_mesh(model, target)
    old = body.data
    mesh_name = f"{body.name}" if target == core_lod.FULL else f"{body.name}_{target}"
    new = build_mesh(model, mesh_name, target, [m for m in old.materials if m is not None])
    try:
        body.data = new
        body.vertex_groups.clear()
        mesh_io.set_vertex_groups(body, list(model.joint_names), lod.skin)
        plan = rp.plan_mesh(model, body.name)
        mesh_io.add_shape_keys(body, plan.shape_keys, lambda spec: _shape_key_coordinates(model, lod, spec))
        # every driver again, now on the new Key, with its parameter mirror; the stage shares the new mesh
        drivers_native.install(rig, model, new.shape_keys)
        identity_stage.ensure(rig)
    except Exception:
        body.data = old
        identity_stage.ensure(rig)
        bpy.data.meshes.remove(new)
        raise
    character.apply_corrective_flag(rig)
    rig.atlas.lod = target
    if old.users == 0:
        bpy.data.meshes.remove(old)
    evaluator.repair(rig)  # the nodes sink's helper follows the new vertex count; caches dropped
    body.update_tag()
    rig.update_tag()
    log.info("'%s' now uses level of detail %s (%d vertices)", rig.name, target or "full", lod.num_vertices)
    return target
