"""Idempotent creation of drivers from :class:`~atlas_addon.core.driverplan.DriverSpec` plain data."""

from __future__ import annotations

import bpy

from ..core import rigplan as rp
from ..core.driverplan import DriverPlan, DriverSpec, plan_drivers
from ..core.kinds import DriverOwner, VariableSource
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["apply_plan", "install", "iter_character_drivers", "make_driver", "remove_drivers"]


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
    if spec_owner == DriverOwner.RIG:
        return rig
    if spec_owner in (DriverOwner.KEY, DriverOwner.KEY_DATA):
        return key
    raise ValueError(spec_owner)


def apply_plan(plan: DriverPlan, rig: bpy.types.Object, key: bpy.types.Key | None) -> list[bpy.types.FCurve]:
    """Create every driver of the plan (idempotent). The custom properties the level-1 drivers write
    (attribute array, partial sums) are created on the body's Key datablock first so every variable
    path resolves (see :mod:`atlas_addon.core.driverplan` for why they live there)."""
    if key is None:
        raise ValueError("the character's body has no shape keys (the Key datablock hosts the attribute drivers)")
    for prop in plan.partial_properties:
        if prop not in key:
            key[prop] = 0.0
    for prop, size in plan.array_properties:  # e.g. the skeletal attributes ℓ (level-1 drivers)
        cur = key.get(prop)
        if cur is None or len(cur) != size:
            key[prop] = [0.0] * size
    sources = {VariableSource.RIG: ("OBJECT", rig), VariableSource.KEY_DATA: ("KEY", key)}  # (id_type, id)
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
    """Remove every driver of a character and create its planned ones from ``model`` (the shape-key
    names are deterministic from the model, so the plan matches the body). Returns the driver count."""
    plan = plan_drivers(model, rp.plan_mesh(model))
    remove_drivers(rig, key)
    return len(apply_plan(plan, rig, key))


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
