"""Bring characters saved by older versions of the add-on to this version's rig layout.

Version 1 (files before issue 13) drove the pose-bone location/scale channels with drivers on the
armature object (reading level-1 attribute drivers on the Key) and the shape keys with drivers
reading ``Object.atlas``, and blended the shape keys on the body itself: every pose change re-ran
those drivers and the blend. Version 2 (:data:`~atlas_addon.core.identity.RIG_VERSION`) applies the
identity to a parameter mirror on the Key and to static, locked bone channels, and blends the keys
on an identity stage (docs/rig.md, "Evaluation path"). :func:`migrate` turns one into the other in
place — parameters, pose, animation, materials, user drivers elsewhere and everything the user
added stay — and stamps ``Object.atlas.rig_version``. The file-load handler migrates every
character of a loaded file; the identity handlers and the API migrate characters that arrive
otherwise (appended, linked).
"""

from __future__ import annotations

import bpy

from .. import character
from ..bridge import armature_io
from ..core import identity as ident
from ..core.errors import AtlasModelError
from ..log import get_logger
from . import native, stage
from .correctives import evaluator, sink

log = get_logger(__name__)

__all__ = ["migrate", "migrate_all", "set_channel_locks"]


def set_channel_locks(rig, model) -> None:
    """Lock the planned location/scale channels against the transform tools (they carry the skeleton)."""
    plan = ident.bone_channels(model)
    order = character.bone_order(rig, model)
    armature_io.set_channel_locks(rig, plan.location_mask[order], plan.scale_mask[order])


def _shared_with_another_character(rig, body) -> bool:
    """A version-1 Alt+D copy shares its body mesh with another character's body (version 2 tells
    them apart by the stage pointer, which version 1 did not have). Migration-time only: a scan."""
    if body.data.users <= 1:
        return False
    return any(
        o != body and o.type == "MESH" and o.data == body.data and character.rig_of(o) not in (None, rig)
        for o in bpy.data.objects
    )


def migrate(rig) -> list[str]:
    """Migrate one character to :data:`~atlas_addon.core.identity.RIG_VERSION` (not inside
    depsgraph handlers). Raises :class:`AtlasModelError` when its model cannot be loaded or does not
    match (the character then keeps working the old way). Returns what was done."""
    old = rig.atlas.rig_version
    if old >= ident.RIG_VERSION:
        return []
    try:
        model = character.model_for(rig)
    except Exception as exc:
        raise AtlasModelError(f"cannot migrate '{rig.name}': its model cannot be loaded ({exc})") from exc
    character.bone_order(rig, model)  # raises AtlasModelError when the bones are not the model's joints
    body = character.body_of(rig)
    done = []
    if body is not None and _shared_with_another_character(rig, body):
        body.data = body.data.copy()  # a version-1 linked duplicate: its own mesh and Key before the stage
        done.append("made a linked duplicate independent")
    key = body.data.shape_keys if body is not None else None
    removed = native.remove_legacy(rig, key, model)
    if removed:
        done.append(f"removed {removed} version-{old} drivers")
    set_channel_locks(rig, model)
    rig.atlas.rig_version = ident.RIG_VERSION  # from here on the identity is applied, not driven
    if key is not None:
        n = native.install(rig, model, key)
        done.append(f"{n} shape-key drivers reading the Key's parameter mirror")
        if stage.ensure(rig):
            done.append("identity stage")
        if rig.atlas.has_correctives:
            sink.ensure(rig)  # the corrective modifier goes after the identity modifier
    character.apply_identity(rig, model, force=True)
    log.info("migrated '%s' from rig version %d to %d: %s", rig.name, old, ident.RIG_VERSION, "; ".join(done))
    return done


def migrate_all() -> int:
    """Migrate every character of the open file that needs it (the load handler). A character whose
    model is missing is left as it was (its old drivers keep working) and reported. Returns the count."""
    done = []
    for obj in list(bpy.data.objects):
        if not character.is_rig(obj) or obj.atlas.rig_version >= ident.RIG_VERSION:
            continue
        try:
            migrate(obj)
            done.append(obj)
        except Exception as exc:  # noqa: BLE001 - a load handler must not fail
            log.warning("ATLAS: '%s' was saved by an older add-on and could not be migrated: %s", obj.name, exc)
    for obj in done:  # a new corrective helper holds zeros, and a file's first evaluation runs no update handlers
        try:
            if obj.atlas.has_correctives:
                evaluator.evaluate_now(obj)
        except Exception as exc:  # noqa: BLE001
            log.warning("ATLAS: the live correctives of '%s' wait for its next update: %s", obj.name, exc)
    return len(done)
