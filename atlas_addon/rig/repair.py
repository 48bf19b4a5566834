"""Repair a character whose parts were damaged or deleted by hand (issue 8 item 9).

The handlers only *report* a broken character, once per problem, and leave it alone (they must not
create data); this module rebuilds what is missing from the plans, as the builder's stages would:
the body pointer, the Armature modifier, the shape keys and every driver, the live-corrective helper,
and a linked duplicate's own data. What cannot be rebuilt in place (no body mesh, a body with another
vertex count, bones that are not the model's joints) raises :class:`AtlasModelError` naming it.
"""

from __future__ import annotations

from .. import character
from ..bridge import mesh_io
from ..core import lod as core_lod
from ..core import rigplan as rp
from ..core.driverplan import plan_drivers
from ..core.errors import AtlasModelError
from ..core.identity import MIRROR_PROPERTIES, RIG_VERSION
from ..core.kinds import KeyKind
from ..drivers import duplicates, migrate
from ..drivers import native as drivers_native
from ..drivers import stage as identity_stage
from ..drivers.correctives import evaluator
from ..drivers.correctives import sink as corrective_sink
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["repair_character"]


def repair_character(rig) -> list[str]:
    """Rebuild what is missing or wrong on a character; returns what was repaired ([] = it was whole)."""
    fixed: list[str] = []
    if rig.atlas.rig_version < RIG_VERSION:
        fixed += migrate.migrate(rig)
    if duplicates.make_independent(rig):
        fixed.append("made a linked duplicate independent")
    body = character.body_of(rig)
    if body is None:
        raise AtlasModelError(f"'{rig.name}' has no body mesh: recreate the character")
    model = character.model_for(rig)
    expected = character.expected_vertices(rig, model)  # the model's, or its level of detail's
    if len(body.data.vertices) != expected:
        raise AtlasModelError(
            f"the body of '{rig.name}' has {len(body.data.vertices)} vertices, its model {expected}: "
            "recreate the character"
        )
    lod = core_lod.lod_mesh(model, rig.atlas.lod) if rig.atlas.lod else None
    character.bone_order(rig, model)  # raises AtlasModelError for bones that are not the model's joints
    if rig.atlas.body != body:
        rig.atlas.body = body
        fixed.append("body pointer")
    mesh = rp.plan_mesh(model)
    for spec in mesh.modifiers:  # the Armature modifier (after the corrective modifier, which comes first)
        mods = [m for m in body.modifiers if m.type == spec.type]
        if not mods:
            mod = body.modifiers.new(spec.name, spec.type)
            for k, v in spec.settings.items():
                setattr(mod, k, v)
            mods = [mod]
            fixed.append(f"{spec.type.title()} modifier")
        if mods[0].object != rig:
            mods[0].object = rig
            fixed.append("Armature modifier target")
    key = body.data.shape_keys
    missing = [s for s in mesh.shape_keys if key is None or s.name not in key.key_blocks]
    if missing:
        mesh_io.add_shape_keys(
            body,
            missing,
            lambda s: (
                None
                if s.kind in (KeyKind.BASIS, KeyKind.CORRECTIVE)
                else (
                    lod.map(rp.shape_key_coordinates(model, s))
                    if lod is not None
                    else rp.shape_key_coordinates(model, s)
                )
            ),
        )
        fixed.append(f"{len(missing)} shape keys")
    key = body.data.shape_keys
    planned = {(d.data_path, 0) for d in plan_drivers(model, mesh).drivers}
    have = {(fc.data_path, fc.array_index) for fc in drivers_native.iter_character_drivers(rig, key)}
    if missing or not planned <= have or any(p not in key for p in MIRROR_PROPERTIES.values()):
        n = drivers_native.install(rig, model, key)
        fixed.append(f"{n} drivers")
    if identity_stage.stage_problem(rig, body) is not None:
        identity_stage.ensure(rig)
        fixed.append("identity stage")
    migrate.set_channel_locks(rig, model)
    if character.apply_identity(rig, model):
        fixed.append("identity (parameter mirror, bone channels)")
    character.apply_corrective_flag(rig)
    if rig.atlas.has_correctives and corrective_sink.helper_problem(rig, body) is not None:
        corrective_sink.ensure(rig)
        fixed.append("corrective helper")
    evaluator.forget(rig)
    rig.update_tag()
    if fixed:
        log.info("repaired '%s': %s", rig.name, ", ".join(fixed))
    return fixed
