"""Animation data access that differs across Blender versions, and bulk keyframe writes.

Blender 4.4 introduced slotted actions (f-curves live in a channel bag per slot, in a keyframe strip
of a layer); 5.0 removed the legacy ``Action.fcurves``, added the ``bpy_extras.anim_utils`` helpers
that 4.4/4.5 lack (``action_ensure_channelbag_for_slot``, ``animdata_get_channelbag_for_assigned_slot``)
and a ``group_name`` argument to ``fcurves.new``. :func:`fcurves` returns the f-curve collection of
the action assigned to an AnimData block on any supported version (4.2+), or None. :func:`new_action`
creates an action for one object (with its slot on 4.4+) and :func:`write_fcurve` fills an f-curve
with one ``foreach_set`` per property (``co``, ``interpolation``): ~4 µs per key instead of ~60 µs
for ``keyframe_insert``. All three are run on bpy 4.2, 4.5 and 5.0 by ``scripts/test_matrix.sh``.
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = ["assign_action", "fcurves", "new_action", "read_fcurve", "write_fcurve"]


def _anim_utils():
    try:
        from bpy_extras import anim_utils
    except ImportError:  # pragma: no cover - every supported Blender ships it
        return None
    return anim_utils


def fcurves(ad):
    """The f-curve collection (supports iteration, ``len`` and ``remove``) of ``ad``'s action."""
    if ad is None or ad.action is None:
        return None
    try:
        anim_utils = _anim_utils()
        getter = getattr(anim_utils, "animdata_get_channelbag_for_assigned_slot", None)  # 5.0+
        if getter is not None:
            bag = getter(ad)
            return bag.fcurves if bag is not None else None
        slot = getattr(ad, "action_slot", None)  # 4.4/4.5: the assigned slot's bag, not the legacy first one
        by_slot = getattr(anim_utils, "action_get_channelbag_for_slot", None)
        if slot is not None and by_slot is not None:
            bag = by_slot(ad.action, slot)
            return bag.fcurves if bag is not None else None
    except Exception:  # noqa: BLE001 - unknown API shape
        return None
    return getattr(ad.action, "fcurves", None)  # 4.2/4.3: no slots


def new_action(obj, name: str):
    """A new action for ``obj`` (not assigned yet) and its f-curve collection: (action, slot, fcurves).

    On 4.4+ the action gets one slot for the object's ID type; on older versions slot is None.
    """
    action = bpy.data.actions.new(name=name)
    slots = getattr(action, "slots", None)
    if slots is None:
        return action, None, action.fcurves
    slot = slots.new(obj.id_type, obj.name)
    ensure = getattr(_anim_utils(), "action_ensure_channelbag_for_slot", None)
    if ensure is not None:  # 5.0+
        bag = ensure(action, slot)
    else:  # 4.4/4.5: the bag lives in a keyframe strip of a layer, made here as 5.0's helper does
        layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
        strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
        bag = strip.channelbag(slot, ensure=True)
    return action, slot, bag.fcurves


def assign_action(obj, action, slot=None) -> None:
    """Assign ``action`` (and its ``slot`` on 4.4+) to ``obj``; None clears the assignment."""
    ad = obj.animation_data_create()
    ad.action = action
    if slot is not None and hasattr(ad, "action_slot"):
        ad.action_slot = slot


def _interpolation_value(name: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[name].value


def write_fcurve(
    fcs, data_path: str, index: int, frames: np.ndarray, values: np.ndarray, group: str = "", interpolation="LINEAR"
):
    """Create one f-curve with a key per (frame, value) (float32, as Blender stores keys)."""
    try:  # 5.0 channel bags: new(data_path, index, group_name)
        fc = fcs.new(data_path=data_path, index=index, group_name=group) if group else fcs.new(data_path, index=index)
    except TypeError:
        try:  # Blender < 4.4: Action.fcurves.new(data_path, index, action_group)
            fc = fcs.new(data_path, index=index, action_group=group)
        except TypeError:  # 4.4/4.5 channel bags: new(data_path, index); the group is set on the curve
            fc = fcs.new(data_path, index=index)
            bag = fcs.data  # the channel bag owning the collection
            fc.group = bag.groups.get(group) or bag.groups.new(group)
    n = len(frames)
    kp = fc.keyframe_points
    kp.add(n)
    co = np.empty((n, 2), dtype=np.float32)
    co[:, 0] = frames
    co[:, 1] = values
    kp.foreach_set("co", co.reshape(-1))
    kp.foreach_set("interpolation", np.full(n, _interpolation_value(interpolation), dtype=np.int32))
    fc.update()
    return fc


def read_fcurve(fc) -> tuple[np.ndarray, np.ndarray]:
    """(frames, values) float32 of an f-curve's keys."""
    n = len(fc.keyframe_points)
    co = np.empty(2 * n, dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    co = co.reshape(n, 2)
    return co[:, 0].copy(), co[:, 1].copy()
