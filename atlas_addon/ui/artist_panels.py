"""Artist controls in the N-panel (issue 14): measurements with targets, hand poses, level of detail.

Like every panel here, ``draw`` only reads (``self.layout`` and ``context``), never writes data and
never raises: a broken model shows a message. Measurements come from ``core.measure`` (cached by
the identity parameters, so redraws cost a few ``foreach_get`` calls and a dictionary lookup).
"""

import bpy

from .. import character
from ..bridge import armature_io
from ..core import Params
from ..core import hands as core_hands
from ..core.measure import label as measure_label
from ..core.measure import measure, unit_kind
from ..log import get_logger, log_once

log = get_logger(__name__)

__all__ = ["PANEL_CLASSES", "ATLAS_PT_hands", "draw_lod_row", "draw_measurements"]


def _identity(rig) -> Params:
    a = rig.atlas
    return Params(
        shape=armature_io.read_values(a.shape),
        skeleton=armature_io.read_values(a.skeleton),
        skeletal_attributes=armature_io.read_values(a.attributes),
    )


def draw_measurements(layout, rig, model) -> None:
    """The Measurements panel body: current values (cm), a target per measurement, solve."""
    a = rig.atlas
    try:
        m = measure(model, _identity(rig)).cm()
    except Exception as exc:  # noqa: BLE001 - draw code must never raise
        log_once(log, f"measure:{rig.name}", f"ATLAS: measurements failed for '{rig.name}': {exc}")
        layout.label(text="Measurements unavailable", icon="ERROR")
        return
    targets = {t.name: t for t in a.measure_targets}
    col = layout.column(align=True)
    header = col.row()
    header.label(text="")
    header.label(text="Now")
    header.label(text="Target (cm)")
    last_kind = None
    for key, value in m.items():
        kind = unit_kind(key)
        if last_kind is not None and kind != last_kind:
            col.separator()
        last_kind = kind
        row = col.row(align=True)
        row.label(text=measure_label(key))
        row.label(text=f"{value:.1f} cm")
        t = targets.get(key)
        if t is None:
            row.label(text="")
            continue
        sub = row.row(align=True)
        sub.prop(t, "use", text="")
        val = sub.row(align=True)
        val.active = t.use
        val.prop(t, "value", text="")
    if not targets:
        layout.operator("atlas.measure_targets_from_current", text="Set Up Targets", icon="ADD")
        return
    row = layout.row(align=True)
    row.prop(a, "measure_hold", text="Keep")
    row = layout.row(align=True)
    row.operator("atlas.solve_measurements", text="Solve to Targets", icon="CON_SIZELIMIT")
    op = row.operator("atlas.measure_targets_from_current", text="", icon="IMPORT")
    op.only_unused = False
    if a.measure_report:
        box = layout.box()
        for line in a.measure_report.split(" | ")[:8]:
            box.label(text=line[:110], icon="INFO")


def draw_lod_row(layout, rig, model) -> None:
    """Current level of detail and the switch (only for models with LODs)."""
    if not model.lod_names:
        return
    row = layout.row(align=True)
    row.label(text="Detail", icon="MOD_DECIM")
    row.operator_menu_enum("atlas.set_lod", "lod", text=(rig.atlas.lod or "full").replace("_", " ").title())


class ATLAS_PT_hands(bpy.types.Panel):
    """Hands (sub-panel of Pose): presets per hand, blend amount, key, mirror, basis sliders."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ATLAS"
    bl_idname = "ATLAS_PT_hands"
    bl_label = "Hands"
    bl_parent_id = "ATLAS_PT_pose"

    @classmethod
    def poll(cls, context):
        return character.active_rig(context) is not None

    def draw(self, context):
        layout = self.layout
        rig = character.active_rig(context)
        try:
            model = character.model_for(rig)
            has = [core_hands.hand_layout(model, s) is not None for s in ("left", "right")]
        except Exception:  # noqa: BLE001 - draw code must never raise
            layout.label(text="Model not available", icon="ERROR")
            return
        if not any(has):
            layout.label(text="No fingers in this model", icon="INFO")
            return
        a = rig.atlas
        layout.prop(context.scene.atlas, "hand_amount", slider=True)
        for side, ok, coll in (("left", has[0], a.hand_left), ("right", has[1], a.hand_right)):
            if not ok:
                continue
            box = layout.box()
            row = box.row()
            row.label(text=f"{side.title()} hand", icon="VIEW_PAN")
            op = row.operator("atlas.hand_key", text="", icon="KEY_HLT")
            op.side = side.upper()
            op = row.operator("atlas.hand_mirror", text="", icon="MOD_MIRROR")
            op.source = side.upper()
            grid = box.grid_flow(row_major=True, columns=4, even_columns=True, align=True)
            for name in (*core_hands.PRESETS, "rest"):
                op = grid.operator("atlas.hand_pose", text=name.title())
                op.side = side.upper()
                op.pose = name.upper()
                op.use_scene_amount = True
            if a.show_hand_basis and len(coll):
                col = box.column(align=True)
                for k, item in enumerate(coll):
                    col.prop(item, "value", text=f"Component {k}", slider=True)
        row = layout.row(align=True)
        row.prop(a, "show_hand_basis", text="Basis Sliders", toggle=True)
        if a.show_hand_basis:
            row.operator("atlas.hand_sync_sliders", text="From Pose", icon="FILE_REFRESH")
            if not len(a.hand_left) and not len(a.hand_right):
                layout.label(text="This model has no hand-pose basis", icon="INFO")


PANEL_CLASSES = (ATLAS_PT_hands,)
