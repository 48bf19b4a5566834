"""Keeps what Blender evaluates equal to every character's identity parameters (docs/rig.md).

The identity (surface shape, expressions, skeleton latents, skeletal attributes) is stored on the
armature object (``Object.atlas``) and *applied* to two places pose changes never re-evaluate
(:func:`atlas_addon.character.apply_identity`): the body Key's parameter mirror, which the
shape-key drivers read, and the planned pose-bone location/scale channels. It is applied

* at once when a slider changes (:func:`on_parameter_edit`, the PropertyGroups' update callback)
  and by ``set_params`` (scripts, presets, operators);
* by ``depsgraph_update_post``, for the characters an update touched, when their parameters differ
  from what was last applied (anything that wrote them without an update callback: ``foreach_set``,
  a script, another add-on, drivers on parameters): Blender then evaluates once more. Characters an
  update did not touch cost nothing (``depsgraph.updates``), so ten characters cost what one does;
* for **animated parameters** (f-curves on ``atlas.shape[i].value`` … in the rig's action): by
  ``frame_change_pre`` from the f-curves at the new frame, before Blender evaluates (one evaluation
  per frame), then checked by ``frame_change_post`` against the evaluated parameters (NLA, drivers
  on parameters), which re-applies them if they differ.

The handlers also keep each character's **identity stage** honest (:mod:`.stage`): a body whose
stage is missing or another character's (a Shift+D copy) falls back to blending its own keys
(exact) and gets its own stage from a timer (the UI) or the next API call (scripts), and a
character saved by an older add-on is migrated the same way (files are migrated on load:
:mod:`.migrate`). Handlers are ``@persistent``, re-entrancy guarded, never raise into Blender and
keep no Blender references (BLEND caches keyed by ``session_uid``).
"""

from __future__ import annotations

import logging

import bpy
import numpy as np
from bpy.app.handlers import persistent

from .. import character
from ..bridge import anim_io
from ..core import caches, ranges
from ..core.identity import RIG_VERSION
from ..core.kinds import ParamGroup, Role
from ..log import get_logger, log_once
from . import duplicates, handlers, migrate, stage

log = get_logger(__name__)

__all__ = ["HANDLERS", "ensure_character", "on_parameter_edit", "sync"]

_APPLIED = caches.cache(
    "applied_identity", caches.Lifetime.BLEND, "the identity values last applied, per rig session_uid"
)
_ANIMATION = caches.cache(
    "identity_animation",
    caches.Lifetime.BLEND,
    "per rig session_uid: its f-curves on identity parameters (signature: action, f-curve and driver counts)",
)
_STAGE_OK = caches.cache(
    "stage_checks", caches.Lifetime.BLEND, "per rig session_uid: the signature of a body/stage found whole"
)
_PENDING = caches.cache(
    "pending_identity_repairs", caches.Lifetime.BLEND, "rig name per session_uid of a queued stage repair or migration"
)

_COLLECTIONS = {
    "shape": ParamGroup.SHAPE,
    "expression": ParamGroup.EXPRESSION,
    "skeleton": ParamGroup.SKELETON,
    "attributes": ParamGroup.ATTRIBUTES,
}
_RANGES = {
    ParamGroup.SHAPE: ranges.SHAPE_RANGE,
    ParamGroup.EXPRESSION: ranges.EXPRESSION_RANGE,
    ParamGroup.SKELETON: ranges.LATENT_RANGE,
    ParamGroup.ATTRIBUTES: ranges.ATTRIBUTE_RANGE,
}


# ---------------------------------------------------------------------------------------- applying
def sync(rig, values=None, model=None, force: bool = False) -> bool:
    """Apply the identity (the stored parameters, or ``values``) where it differs from what was last
    applied; True if anything was written. Cheap when nothing changed."""
    vals = values if values is not None else character.identity_values(rig)
    last = _APPLIED.get(rig.session_uid)
    if force or last is None:
        groups = character.APPLIED_GROUPS
    else:
        groups = tuple(g for g in character.APPLIED_GROUPS if not np.array_equal(vals[g], last[g]))
        if not groups:
            return False
    wrote = character.apply_identity(rig, model, groups=groups, values=vals, force=force)
    _APPLIED[rig.session_uid] = vals
    return wrote


def on_parameter_edit(rig, group: ParamGroup) -> None:
    """A slider of ``group`` changed (PropertyGroup update callback): apply that group now."""
    try:
        if not character.is_rig(rig):
            return
        if rig.atlas.rig_version < RIG_VERSION:
            rig.update_tag()  # not migrated yet: its old drivers read the parameters themselves
            return
        character.apply_identity(rig, groups=(group,))
        _APPLIED[rig.session_uid] = character.identity_values(rig)
    except Exception as exc:  # noqa: BLE001 - an update callback must never raise into Blender
        log_once(
            log,
            f"identity-edit:{getattr(rig, 'name', '?')}:{type(exc).__name__}",
            f"ATLAS: could not apply a parameter of '{getattr(rig, 'name', rig)}': {exc}",
            exc_info=True,
        )


def ensure_character(rig) -> list[str]:
    """Make a character whole for this add-on version (not inside depsgraph handlers): migrate a
    character saved by an older version, make a linked duplicate independent, give a character
    (e.g. a Shift+D copy) its own identity stage. Returns what was done ([] = it was whole)."""
    done = []
    if rig.atlas.rig_version < RIG_VERSION:
        done += migrate.migrate(rig)
    if duplicates.make_independent(rig):
        done.append("made a linked duplicate independent")
    body = character.body_of(rig)
    has_key = body is not None and body.data.shape_keys is not None
    if has_key and stage.stage_problem(rig, body) is not None and stage.ensure(rig):
        done.append("identity stage")
        _STAGE_OK.pop(rig.session_uid, None)
    if done:
        sync(rig, force=True)
    return done


# ---------------------------------------------------------------------------------------- checks
def _check_stage(rig, body) -> None:
    """Cheap per update: a body reads its own stage, or falls back (and a repair is queued)."""
    st = rig.atlas.identity_stage
    sig = (body.data.session_uid, st.session_uid if st is not None else 0, len(body.modifiers))
    if _STAGE_OK.get(rig.session_uid) == sig:
        return
    problem = stage.stage_problem(rig, body)
    if problem is None:
        if not body.show_only_shape_key:  # whole again (e.g. after undo of a fallback)
            body.show_only_shape_key = True
            body.active_shape_key_index = 0
        _STAGE_OK[rig.session_uid] = sig
        return
    stage.fall_back(body)
    if problem not in ("foreign", "it has no identity stage"):
        log_once(
            log,
            f"health:{rig.name}:stage",
            f"ATLAS '{rig.name}': {problem}: its body blends its own shape keys (exact, slower); "
            "use Repair Character (api.repair_character)",
            level=logging.WARNING,
        )
    _schedule(rig)


def _schedule(rig) -> None:
    """Run :func:`ensure_character` from a timer (data must not be created inside depsgraph
    handlers). Background scripts: every API call does it, and file loads migrate."""
    uid, name = rig.session_uid, rig.name
    if uid in _PENDING or bpy.app.background:
        return
    _PENDING[uid] = name

    def run():
        _PENDING.pop(uid, None)
        obj = bpy.data.objects.get(name)
        if obj is not None and obj.type == "ARMATURE" and obj.atlas.role == Role.RIG:
            try:
                ensure_character(obj)
            except Exception:  # noqa: BLE001
                log_once(log, f"identity-repair:{name}", f"ATLAS: could not repair '{name}'", exc_info=True)

    bpy.app.timers.register(run, first_interval=0.0)


def _animation(rig) -> list:
    """(group, index, f-curve) of every f-curve of the rig's action on an identity parameter, plus a
    ``None`` entry when something else may animate them (NLA, drivers). Cached per rig; the entry is
    dropped when the action changes (:func:`_post` sees the action among the updated datablocks)."""
    ad = rig.animation_data
    if ad is None:
        return []
    act = ad.action
    sig = (act.session_uid if act is not None else None, len(ad.drivers), len(ad.nla_tracks))
    hit = _ANIMATION.get(rig.session_uid)
    if hit is not None and hit[0] == sig:
        return hit[1]
    found = []
    for fc in (anim_io.fcurves(ad) if act is not None else None) or ():
        parsed = _parse(fc.data_path)
        if parsed is not None and not fc.mute:
            found.append((*parsed, fc))
    others = bool(len(ad.nla_tracks)) or any(_parse(d.data_path) is not None for d in ad.drivers)
    out = found + ([None] if others else [])  # None: evaluated values must be checked after evaluation
    _ANIMATION[rig.session_uid] = (sig, out)
    return out


def _parse(path: str):
    """(group, index) of ``atlas.<collection>[i].value``, else None."""
    if not path.startswith("atlas.") or not path.endswith("].value"):
        return None
    coll, _, rest = path[len("atlas.") :].partition("[")
    group = _COLLECTIONS.get(coll)
    if group is None:
        return None
    try:
        return group, int(rest[: -len("].value")])
    except ValueError:
        return None


# ---------------------------------------------------------------------------------------- handlers
def _may_write(scene, depsgraph) -> bool:
    return handlers.may_write(
        scene, depsgraph, log, "identity-render-lock", "keyed identity parameters are not applied"
    )


def _frame_pre(scene, depsgraph) -> None:
    """Animated parameters: apply their values at the new frame before Blender evaluates it."""
    if not _may_write(scene, depsgraph):
        return
    frame = scene.frame_current + scene.frame_subframe
    for rig in character.scene_rigs(scene):
        try:
            if rig.atlas.rig_version < RIG_VERSION:
                continue
            anim = [item for item in _animation(rig) if item is not None]
            if not anim:
                continue
            values = character.identity_values(rig)
            for group, index, fc in anim:
                if index < values[group].size:
                    lo, hi = _RANGES[group]
                    values[group][index] = np.float32(min(max(fc.evaluate(frame), lo), hi))
            sync(rig, values)
        except Exception as exc:  # noqa: BLE001 - never raise into Blender
            log_once(
                log,
                f"identity:{rig.name}:{type(exc).__name__}",
                f"ATLAS: could not apply the animated identity of '{rig.name}': {exc}",
                exc_info=True,
            )


def _post(scene, depsgraph, frame_change: bool) -> None:
    """After an evaluation, for every character it touched: queue migration of an old character,
    keep its stage honest, and apply parameters that changed without an update callback
    (``foreach_set``, drivers, NLA; animated values are read from the evaluated rig). A write makes
    Blender evaluate once more. Characters the update did not touch cost nothing."""
    if not _may_write(scene, depsgraph):
        return
    updated = handlers.updated_ids(depsgraph)
    for rig in character.scene_rigs(scene):
        try:
            touched = updated is None or rig.session_uid in updated
            body = character.body_of(rig)
            if not touched and (body is None or body.session_uid not in updated):
                continue
            ad = rig.animation_data
            act = ad.action if ad is not None else None
            # keys may have been added or removed (frame changes list every animated action: not those)
            if not frame_change and act is not None and updated is not None and act.session_uid in updated:
                _ANIMATION.pop(rig.session_uid, None)
            if rig.atlas.rig_version < RIG_VERSION:
                _schedule(rig)
                continue
            if not frame_change and body is not None and body.data.shape_keys is not None:
                _check_stage(rig, body)
            anim = _animation(rig)
            if frame_change and not anim:
                continue
            src = rig.evaluated_get(depsgraph) if (anim and depsgraph is not None) else rig
            sync(rig, character.identity_values(src))
        except Exception as exc:  # noqa: BLE001
            log_once(
                log,
                f"identity-post:{rig.name}:{type(exc).__name__}",
                f"ATLAS: could not check the identity of '{rig.name}': {exc}",
                exc_info=True,
            )


_guarded = handlers.Guard(log, "identity-handler", "ATLAS identity handler failed")


@persistent
def on_depsgraph_update_post(scene, depsgraph=None):
    _guarded(_post, scene, depsgraph, False)


@persistent
def on_frame_change_pre(scene, depsgraph=None):
    _guarded(_frame_pre, scene, depsgraph)


@persistent
def on_frame_change_post(scene, depsgraph=None):
    _guarded(_post, scene, depsgraph, True)


#: (bpy.app.handlers list name, handler), registered by :mod:`atlas_addon.registration` before the
#: live-corrective handlers (the identity is applied before the correctives are predicted)
HANDLERS = (
    ("depsgraph_update_post", on_depsgraph_update_post),
    ("frame_change_pre", on_frame_change_pre),
    ("frame_change_post", on_frame_change_post),
)
