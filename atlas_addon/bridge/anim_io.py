"""Animation data access that differs across Blender versions.

Blender 4.4 introduced slotted actions (f-curves live in a channel bag per slot); 5.0 removed the
legacy ``Action.fcurves``. :func:`fcurves` returns the f-curve collection of the action assigned to
an AnimData block on any supported version (4.2+), or None.
"""

from __future__ import annotations

__all__ = ["fcurves"]


def fcurves(ad):
    """The f-curve collection (supports iteration, ``len`` and ``remove``) of ``ad``'s action."""
    if ad is None or ad.action is None:
        return None
    try:
        from bpy_extras import anim_utils

        getter = getattr(anim_utils, "animdata_get_channelbag_for_assigned_slot", None)
        if getter is not None:
            bag = getter(ad)
            return bag.fcurves if bag is not None else None
    except Exception:  # noqa: BLE001 - unknown API shape
        return None
    return getattr(ad.action, "fcurves", None)
