"""Linked duplicates (Alt+D) of a character become characters of their own.

A character's body mesh carries its Key, and the Key holds the parameter mirror its shape-key drivers
read (:mod:`atlas_addon.core.identity`); the hidden identity stage shares the mesh. Alt+D copies the objects but
*shares* the mesh, so the copy's body shows the original's Key: its shape sliders would have to
write into the original's mirror, and a corrective written into the shared Key would reach the
original too (3-6 cm off ``Model.forward``). Sharing cannot work for a
driven body, and the user asked for another instance of the character, so the copy is made a full
character — own mesh data and Key (a copy), drivers re-planned onto its own rig, its own corrective
helper — and a warning says so. Refusing (deleting or disabling the copy) would undo what the user
just did for no gain; the copy costs what a Shift+D copy costs.

:func:`foreign_owner` is the cheap test (the copied stage pointer) the handlers run so they never write
into a Key another character owns; they defer the fix to a timer
(data must not change inside depsgraph handlers), and every API call fixes it at once (scripts and
background sessions, where timers do not run).
"""

from __future__ import annotations

from .. import character
from ..log import get_logger
from . import native, stage
from .correctives import sink

log = get_logger(__name__)

__all__ = ["foreign_owner", "make_independent"]


def foreign_owner(rig, body):
    """The other rig whose parameters ``body``'s shared Key follows (``rig`` is a linked duplicate),
    or None. Cheap: a few pointers (:func:`atlas_addon.character.key_owner`)."""
    key = body.data.shape_keys
    if key is None:
        return None
    return character.key_owner(rig, key)


def make_independent(rig) -> bool:
    """Give a linked duplicate its own mesh data, Key, drivers and corrective helper. True if it was one.
    Not for depsgraph handlers (it creates datablocks)."""
    body = character.body_of(rig)
    if body is None:
        return False
    owner = foreign_owner(rig, body)
    if owner is None:
        return False
    shared = body.data
    body.data = shared.copy()  # the Key is copied with the mesh (its drivers may still read the owner's)
    model = character.model_for(rig)
    n = native.install(rig, model, body.data.shape_keys)  # own drivers and mirror
    stage.ensure(rig)  # a stage of its own, sharing the new mesh (the copy's pointer names the owner's)
    character.apply_corrective_flag(rig)
    if rig.atlas.has_correctives:
        sink.ensure(rig)  # a helper of its own (the copy's pointer still names the owner's)
    rig.update_tag()
    body.update_tag()
    log.warning(
        "'%s' was a linked duplicate of '%s' sharing its body mesh '%s': it now has its own mesh '%s', "
        "shape keys and %d drivers, and poses independently",
        rig.name,
        owner.name,
        shared.name,
        body.data.name,
        n,
    )
    return True
