"""Idempotent creation of drivers from :class:`~atlas_addon.core.driverplan.DriverSpec` plain data."""

from __future__ import annotations

import bpy

from .. import character
from ..core import rigplan as rp
from ..core.driverplan import DriverPlan, DriverSpec, plan_drivers
from ..core.identity import LEGACY_KEY_PROPERTIES
from ..core.kinds import DriverOwner, VariableSource
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["apply_plan", "install", "iter_character_drivers", "make_driver", "remove_drivers", "remove_legacy"]


def make_driver(
    owner: bpy.types.ID,
    data_path: str,
    index: int,
    expression: str,
    variables: list[tuple[str, str, bpy.types.ID, str]],
) -> bpy.types.FCurve:
    """Create or reset the driver of ``owner.data_path[index]`` (index -1 = scalar).

    Old variables, modifiers and keyframes are removed (also the two identity keyframes Blender 5.0
    adds to a new driver curve), so calling it twice gives the same driver.
    ``variables`` are (name, id_type, id, data_path) single-property targets.
    """
    ad = owner.animation_data or owner.animation_data_create()
    idx = max(index, 0)
    fc = ad.drivers.find(data_path, index=idx)
    if fc is None:
        fc = ad.drivers.new(data_path, index=idx)
    for m in list(fc.modifiers):
        fc.modifiers.remove(m)
    # Blender 5.0 gives a new driver F-Curve two Bezier keyframes (0,0) and (1,1) as an "identity"
    # mapping; evaluating through that curve is not exact (values in (0, 1e-4] come out as 0, 0.5 as
    # 0.49999994). Without keyframes the driver value is used as is.
    if len(fc.keyframe_points):
        fc.keyframe_points.clear()
    drv = fc.driver
    drv.type = "SCRIPTED"
    drv.use_self = False
    for v in list(drv.variables):
        drv.variables.remove(v)
    for name, id_type, target_id, path in variables:
        var = drv.variables.new()
        var.name = name
        var.type = "SINGLE_PROP"
        t = var.targets[0]
        t.id_type = id_type
        t.id = target_id
        t.data_path = path
    drv.expression = expression
    fc.mute = False
    return fc


def _owner(spec_owner: DriverOwner, rig, key):
    if spec_owner == DriverOwner.KEY:
        return key
    raise ValueError(spec_owner)


def apply_plan(plan: DriverPlan, rig: bpy.types.Object, key: bpy.types.Key | None) -> list[bpy.types.FCurve]:
    """Create every driver of the plan (idempotent). The parameter mirror the drivers read (array
    custom properties of the body's Key) is created first, so every variable path resolves; the
    caller fills it (:func:`atlas_addon.character.apply_identity`). See
    :mod:`atlas_addon.core.driverplan` for why the drivers read the Key, not the armature."""
    if key is None:
        raise ValueError("the character's body has no shape keys (its Key hosts the drivers and the mirror)")
    for prop, size in plan.array_properties:
        cur = key.get(prop)
        if cur is None or len(cur) != size:
            key[prop] = [0.0] * size
    sources = {VariableSource.KEY_DATA: ("KEY", key)}  # (id_type, id)
    out = []
    for spec in plan.drivers:
        owner = _owner(spec.owner, rig, key)
        variables = [(v.name, *sources[v.source], v.data_path) for v in spec.variables]
        out.append(make_driver(owner, spec.data_path, spec.index, spec.expression, variables))
    return out


def remove_drivers(rig: bpy.types.Object, key: bpy.types.Key | None, plan: DriverPlan | None = None) -> int:
    """Remove the character's drivers (all of them on the rig object/data and the body's Key when no
    plan is given, else only the planned channels)."""
    n = 0
    for owner in (rig, rig.data, key):
        if owner is None or owner.animation_data is None:
            continue
        wanted = None if plan is None else {(d.data_path, max(d.index, 0)) for d in plan.drivers}
        for fc in list(owner.animation_data.drivers):
            if wanted is None or (fc.data_path, fc.array_index) in wanted:
                owner.animation_data.drivers.remove(fc)
                n += 1
    return n


def install(rig: bpy.types.Object, model, key: bpy.types.Key | None) -> int:
    """Remove the planned (and version-1) drivers of a character and create its planned ones from
    ``model`` (the shape-key names are deterministic from the model, so the plan matches the body),
    with the Key's parameter mirror filled from the rig. Returns the driver count."""
    plan = plan_drivers(model, rp.plan_mesh(model))
    remove_drivers(rig, key, plan)  # the planned channels only: a user's own drivers stay
    remove_legacy(rig, key, model)
    n = len(apply_plan(plan, rig, key))
    character.apply_identity(rig, model, force=True)
    return n


def _is_legacy_bone_channel(fc, joints: set[str]) -> bool:
    path = fc.data_path
    if not path.startswith('pose.bones["') or not path.endswith(('"].location', '"].scale')):
        return False
    name = path[len('pose.bones["') : path.rindex('"]')]
    return bpy.utils.unescape_identifier(name) in joints


def remove_legacy(rig: bpy.types.Object, key: bpy.types.Key | None, model) -> int:
    """Remove what version-1 characters drove and stored that this version does not (their pose-bone
    location/scale drivers on the model's joints, the Key's level-1 attribute drivers and partial
    sums). Drivers a user added elsewhere are kept. Returns the number of drivers removed."""
    joints = set(model.joint_names)
    n = 0
    ad = rig.animation_data
    if ad is not None:
        for fc in list(ad.drivers):
            if _is_legacy_bone_channel(fc, joints):
                ad.drivers.remove(fc)
                n += 1
    if key is not None:
        kad = key.animation_data
        if kad is not None:
            for fc in list(kad.drivers):
                if fc.data_path.startswith('["') and fc.data_path[2:].startswith(LEGACY_KEY_PROPERTIES):
                    kad.drivers.remove(fc)
                    n += 1
        for prop in [p for p in key.keys() if p.startswith(LEGACY_KEY_PROPERTIES)]:  # noqa: SIM118 - an ID
            del key[prop]
    return n


def iter_character_drivers(rig: bpy.types.Object, key: bpy.types.Key | None):
    """All driver FCurves of a character (rig object, armature data, body shape keys)."""
    for owner in (rig, rig.data, key):
        if owner is not None and owner.animation_data is not None:
            yield from owner.animation_data.drivers


def spec_for(plan: DriverPlan, fc: bpy.types.FCurve) -> DriverSpec | None:
    for d in plan.drivers:
        if d.data_path == fc.data_path and max(d.index, 0) == fc.array_index:
            return d
    return None
