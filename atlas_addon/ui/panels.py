"""The ATLAS sidebar tab. ``draw`` only reads: it uses ``self.layout`` and ``context`` and nothing else,
never writes data and never raises (a broken model shows a message). Measurements are cached by a
hash of the skeleton parameters (core.measure), so redraws cost a few ``foreach_get`` calls."""

import os

import bpy

from .. import character, preferences
from ..core import export_plan as ep
from ..core.kinds import CorrectiveTarget
from ..core.naming import expression_group
from ..drivers.correctives import sink as corrective_sink
from ..log import get_logger, log_once
from . import artist_panels

log = get_logger(__name__)

DEFAULT_SHAPE_SLIDERS = 10


def _prefs():
    return preferences.get_preferences()


def _model_or_message(rig):
    """(model, None) or (None, message) without raising."""
    try:
        return character.model_for(rig), None
    except Exception as exc:  # noqa: BLE001 - draw code must never raise
        log_once(log, f"model:{rig.name}:{exc}", f"ATLAS: cannot load the model of '{rig.name}': {exc}")
        return None, str(exc)


class _AtlasPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ATLAS"


class _CharacterPanel(_AtlasPanel):
    bl_parent_id = "ATLAS_PT_main"

    @classmethod
    def poll(cls, context):
        return character.active_rig(context) is not None


class ATLAS_PT_main(_AtlasPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_main"
    bl_label = "ATLAS"

    def draw(self, context):
        layout = self.layout
        rig = character.active_rig(context)
        if rig is None:
            layout.label(text="No ATLAS character selected", icon="INFO")
            rigs = character.iter_rigs(context.scene)
            for r in rigs[:20]:
                op = layout.operator("atlas.select_character", text=r.name, icon="ARMATURE_DATA")
                op.name = r.name
            return
        a = rig.atlas
        row = layout.row()
        row.label(text=rig.name, icon="ARMATURE_DATA")
        row.label(text=a.model_name or "built-in body")
        model, msg = _model_or_message(rig)
        if model is None:
            box = layout.box()
            box.label(text="Model not available:", icon="ERROR")
            box.label(text=msg[:120])
            box.prop(a, "model_path")
            return
        problems = character.problems(rig, model)
        body = character.body_of(rig)
        if body is not None and a.has_correctives and a.corrective_target == CorrectiveTarget.NODES:
            helper = corrective_sink.helper_problem(rig, body)
            if helper is not None and helper != "foreign":
                problems.append(helper)
        if problems:
            box = layout.box()
            box.label(text="This character needs repair:", icon="ERROR")
            for p in problems[:6]:
                box.label(text=p[:120])
            box.operator("atlas.repair_character", icon="TOOL_SETTINGS")
        if character.fingerprint_mismatch(rig, model):
            box = layout.box()
            box.label(text="Model file changed since this character was built", icon="ERROR")
            box.operator("atlas.rebuild_drivers", icon="FILE_REFRESH")
        artist_panels.draw_lod_row(layout, rig, model)  # level of detail (issue 14)
        prefs = _prefs()
        if prefs is not None and prefs.show_debug:
            col = layout.column(align=True)
            col.label(text=f"Fingerprint {a.fingerprint}")
            col.operator("atlas.rebuild_drivers", icon="FILE_REFRESH")


class ATLAS_PT_create(_AtlasPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_create"
    bl_label = "Create"
    bl_parent_id = "ATLAS_PT_main"

    def draw(self, context):
        layout = self.layout
        s = context.scene.atlas
        col = layout.column()
        col.prop(s, "model_path", text="Model")
        col.prop(s, "use_random")
        if s.use_random:
            col.prop(s, "seed")
        else:
            col.prop(s, "preset")
        col.prop(s, "lod")
        op = col.operator("atlas.add_human", text="Add Human", icon="ADD")
        op.use_scene_settings = True
        rig = character.active_rig(context)
        if rig is not None:
            box = layout.box()
            box.label(text=f"Identity of '{rig.name}'")
            row = box.row(align=True)
            op = row.operator("atlas.randomize", text="Random", icon="FILE_REFRESH")
            op.seed = s.seed
            if not s.use_random and s.preset not in ("", "NONE"):
                op = row.operator("atlas.apply_preset", text="Apply Preset", icon="IMPORT")
                op.name = s.preset


class ATLAS_PT_body(_CharacterPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_body"
    bl_label = "Body"

    def draw(self, context):
        layout = self.layout
        a = character.active_rig(context).atlas
        prefs = _prefs()
        n_show = prefs.shape_sliders if prefs is not None else DEFAULT_SHAPE_SLIDERS
        header = layout.row()
        header.label(text=f"Surface shape ({len(a.shape)})")
        op = header.operator("atlas.reset_params", text="", icon="LOOP_BACK")
        op.group = "SHAPE"
        col = layout.column(align=True)
        shown = a.shape if a.show_all_shapes else list(a.shape)[:n_show]
        for item in shown:
            col.prop(item, "value", text=item.name, slider=True)
        if len(a.shape) > n_show:
            layout.prop(
                a,
                "show_all_shapes",
                text=f"Show all {len(a.shape)}" if not a.show_all_shapes else "Show fewer",
                toggle=True,
            )


def _group_box(layout, ui_item, title: str, count: int, reset_group: str):
    box = layout.box()
    row = box.row()
    row.prop(ui_item, "expanded", text="", emboss=False, icon="TRIA_DOWN" if ui_item.expanded else "TRIA_RIGHT")
    row.label(text=f"{title.title()} ({count})")
    op = row.operator("atlas.reset_params", text="", icon="LOOP_BACK")
    op.group = reset_group
    op.name = ui_item.name
    return box


class ATLAS_PT_skeleton(_CharacterPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_skeleton"
    bl_label = "Skeleton"

    def draw(self, context):
        layout = self.layout
        a = character.active_rig(context).atlas
        row = layout.row()
        row.label(text=f"Skeleton latents ({len(a.skeleton)})")
        op = row.operator("atlas.reset_params", text="", icon="LOOP_BACK")
        op.group = "SKELETON"
        col = layout.column(align=True)
        for item in a.skeleton:
            col.prop(item, "value", text=item.name.replace("skeleton_", "Latent "), slider=True)
        layout.separator()
        row = layout.row()
        row.label(text=f"Attributes ({len(a.attributes)})")
        op = row.operator("atlas.reset_params", text="", icon="LOOP_BACK")
        op.group = "ATTRIBUTES"
        by_group: dict[str, list] = {}
        for item in a.attributes:
            by_group.setdefault(item.group, []).append(item)
        for ui in a.attribute_groups_ui:
            items = by_group.get(ui.name, [])
            box = _group_box(layout, ui, ui.name or "other", len(items), "ATTRIBUTE_GROUP")
            if ui.expanded:
                col = box.column(align=True)
                for item in items:
                    label = item.name + (" (log2)" if item.kind == "scale" else "")
                    col.prop(item, "value", text=label, slider=True)


class ATLAS_PT_face(_CharacterPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_face"
    bl_label = "Face"

    @classmethod
    def poll(cls, context):
        rig = character.active_rig(context)
        return rig is not None and len(rig.atlas.expression) > 0

    def draw(self, context):
        layout = self.layout
        a = character.active_rig(context).atlas
        row = layout.row()
        row.label(text=f"Expressions ({len(a.expression)})")
        op = row.operator("atlas.reset_params", text="", icon="LOOP_BACK")
        op.group = "EXPRESSION"
        by_group: dict[str, list] = {}
        for item in a.expression:
            by_group.setdefault(expression_group(item.name), []).append(item)
        for ui in a.expression_groups_ui:
            items = by_group.get(ui.name, [])
            box = _group_box(layout, ui, ui.name, len(items), "EXPRESSION_GROUP")
            if ui.expanded:
                col = box.column(align=True)
                for item in items:
                    col.prop(item, "value", text=item.name, slider=True)


class ATLAS_PT_measurements(_CharacterPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_measurements"
    bl_label = "Measurements"

    def draw(self, context):
        layout = self.layout
        rig = character.active_rig(context)
        model, _msg = _model_or_message(rig)
        if model is None:
            layout.label(text="Model not available", icon="ERROR")
            return
        artist_panels.draw_measurements(layout, rig, model)  # targets and solve (issue 14)


class ATLAS_PT_pose(_CharacterPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_pose"
    bl_label = "Pose"

    def draw(self, context):
        layout = self.layout
        rig = character.active_rig(context)
        row = layout.row(align=True)
        for kind, text in (("REST", "Rest"), ("A_POSE", "A-Pose"), ("T_POSE", "T-Pose")):
            op = row.operator("atlas.pose_preset", text=text)
            op.kind = kind
        row = layout.row(align=True)
        op = row.operator("atlas.pose_preset", text="Demo Pose", icon="POSE_HLT")
        op.kind = "DEMO"
        row.operator("atlas.clear_pose", text="Zero Pose", icon="LOOP_BACK")
        a = rig.atlas
        if a.has_correctives:
            box = layout.box()
            row = box.row()
            row.enabled = not a.correctives_baked
            row.prop(a, "correctives", text="Live Pose Correctives")
            sub = box.row()
            sub.enabled = a.correctives and not a.correctives_baked
            sub.prop(a, "corrective_target", text="Target")
            row = box.row(align=True)
            row.operator("atlas.bake_correctives", text="Bake Range", icon="REC")
            if a.correctives_baked:
                row.operator("atlas.clear_baked_correctives", text="Clear Bake", icon="X")
                box.label(text="Baked: live evaluation paused", icon="INFO")
        else:
            sub = layout.row()
            sub.enabled = False
            sub.label(text="No pose correctives in this model")


class ATLAS_PT_animation(_CharacterPanel, bpy.types.Panel):
    bl_idname = "ATLAS_PT_animation"
    bl_label = "Animation"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        rig = character.active_rig(context)
        col = layout.column(align=True)
        col.operator("atlas.import_bvh", text="Import BVH...", icon="IMPORT")
        row = col.row(align=True)
        row.operator("atlas.load_params_sequence", text="Load Sequence...", icon="FILE")
        row.operator("atlas.save_params_sequence", text="Save Sequence...", icon="EXPORT")
        ad = rig.animation_data
        act = ad.action if ad is not None else None
        if act is not None:
            lo, hi = act.frame_range
            layout.label(text=f"Action: {act.name} ({int(lo)}..{int(hi)})", icon="ACTION")


# ---------------------------------------------------------------------- single-image fitting (issue 12)
class ATLAS_PT_fit(_AtlasPanel, bpy.types.Panel):
    """Fit the active character (or a new one) to a photo; shows the last fit's figures."""

    bl_idname = "ATLAS_PT_fit"
    bl_label = "Fit"
    bl_parent_id = "ATLAS_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        s = context.scene.atlas.fit
        col = layout.column()
        col.prop(s, "image_path")
        col.prop(s, "mask_path")
        col.prop(s, "keypoints_path")
        row = col.row(align=True)
        row.prop(s, "estimate_focal", text="Estimate Focal")
        sub = row.row()
        sub.enabled = not s.estimate_focal
        sub.prop(s, "focal_mm", text="")
        rig = character.active_rig(context)
        text = f"Fit '{rig.name}'" if rig is not None else "Fit New Character"
        layout.operator("atlas.fit_image", text=text, icon="IMAGE_REFERENCE")
        if not s.keypoints_path:
            layout.label(text="No keypoints file: the optional MediaPipe detector runs", icon="INFO")
        if rig is None or not rig.atlas.fit.has_fit:
            return
        f = rig.atlas.fit
        box = layout.box()
        box.label(text="Last fit", icon="CHECKMARK")
        grid = box.grid_flow(columns=2, even_columns=True)
        grid.label(text="Keypoint error")
        grid.label(text=f"{f.keypoint_error_px:.1f} px")
        grid.label(text="Mask IoU")
        grid.label(text="—" if f.mask_iou < 0 else f"{f.mask_iou:.3f}")
        grid.label(text="Time")
        grid.label(text=f"{f.seconds:.1f} s")
        grid.label(text="Photo")
        grid.label(text=f"{f.width}×{f.height} px")
        if f.camera is not None:
            box.operator("atlas.fit_use_camera", icon="CAMERA_DATA")


class ATLAS_PT_export(_CharacterPanel, bpy.types.Panel):
    """Export for animation pipelines (the settings live on the scene; File › Export has the same)."""

    bl_idname = "ATLAS_PT_export"
    bl_label = "Export"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        rig = character.active_rig(context)
        s = context.scene.atlas.export
        col = layout.column(align=True)
        col.prop(s, "format")
        col.prop(s, "preset")
        col = layout.column(align=True)
        col.prop(s, "animation", text="Animation (frame range)")
        if s.animation:
            col.prop(s, "use_scene_range")
            if not s.use_scene_range:
                row = col.row(align=True)
                row.prop(s, "frame_start")
                row.prop(s, "frame_end")
            col.prop(s, "frame_step")
        col = layout.column(align=True)
        if rig.atlas.has_correctives:
            col.prop(s, "correctives")
            if s.correctives == "AUTO" and not rig.atlas.correctives:
                col.label(text="Live correctives are off: not exported", icon="INFO")
        col.prop(s, "expressions")
        col.prop(s, "shape_targets")
        col.prop(s, "exact")
        if s.format == "USD":
            col.prop(s, "usd_points")
        op = layout.operator("atlas.export_character", text="Export…", icon="EXPORT")
        op.use_scene_settings = True
        ext = os.path.splitext(s.last_path)[1].lower()
        if s.last_path and ext in ep.FORMAT_EXTENSIONS.get(s.format, ()):
            row = layout.row()
            row.operator_context = "EXEC_DEFAULT"  # no file browser: write the last file again
            op = row.operator("atlas.export_character", text="Export Again", icon="FILE_REFRESH")
            op.use_scene_settings = True
            op.filepath = bpy.path.abspath(s.last_path)
            layout.label(text=bpy.path.basename(s.last_path), icon="FILE")


PANEL_CLASSES = (
    ATLAS_PT_main,
    ATLAS_PT_create,
    ATLAS_PT_body,
    ATLAS_PT_skeleton,
    ATLAS_PT_face,
    ATLAS_PT_measurements,
    ATLAS_PT_pose,
    *artist_panels.PANEL_CLASSES,
    ATLAS_PT_animation,
    ATLAS_PT_fit,  # single-image fitting (issue 12)
    ATLAS_PT_export,
)
