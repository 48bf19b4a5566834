"""Animation data access that differs across Blender versions.

Blender 4.4 introduced slotted actions (f-curves live in a channel bag per slot); 5.0 removed the
legacy ``Action.fcurves``. :func:`fcurves` returns the f-curve collection of the action assigned to
an AnimData block on any supported version (4.2+), or None.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fcurves", "write_fcurve"]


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


def write_fcurve(action, datablock, data_path: str, index: int, frames, values, interpolation: str = "LINEAR"):
    """Create (or replace the keys of) one f-curve of ``action`` (assigned to ``datablock``) with
    keyframes (frames[i], values[i]) in bulk (``keyframe_points.add`` + ``foreach_set``)."""
    ensure = getattr(action, "fcurve_ensure_for_datablock", None)
    if ensure is not None:  # Blender 4.4+: slotted actions
        fc = ensure(datablock, data_path, index=index)
    else:  # legacy actions (4.2, 4.3)
        fc = action.fcurves.find(data_path, index=index) or action.fcurves.new(data_path, index=index)
    kps = fc.keyframe_points
    if len(kps):
        kps.clear()
    n = len(frames)
    kps.add(n)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    co[:, 1] = values
    kps.foreach_set("co", co.reshape(-1))
    codes = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}
    kps.foreach_set("interpolation", np.full(n, codes[interpolation], dtype=np.int32))
    fc.update()
    return fc
