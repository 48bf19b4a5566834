"""File › Export › ATLAS Character: one operator for FBX, glTF and USD with the pipeline presets.

Modal in the UI (progress bar, Esc cancels between steps: sampling frames, planning, building the
copy, writing); runs to the end without a window (background, scripts). Exporting never changes
the character, so the operator has no undo step.
"""

import os

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from .. import character
from ..core import export_plan as ep
from ..core.errors import AtlasError
from ..export import exporter
from ..props import EXPORT_SETTING_NAMES, ExportSettingsProps
from .base import RERAISE, AtlasOperatorMixin, ModalProgressMixin


def options_from(props) -> dict:
    """Export options from an operator or the panel's settings (same property names)."""
    opts = dict(
        animation=props.animation,
        frame_step=props.frame_step,
        correctives=props.correctives,
        exact=props.exact,
        expressions=props.expressions,
        shape_targets=props.shape_targets,
        usd_points=props.usd_points and props.format == "USD",
    )
    if props.animation and not props.use_scene_range:
        opts.update(frame_start=props.frame_start, frame_end=props.frame_end)
    return opts


class ATLAS_OT_export_character(
    ExportSettingsProps, ModalProgressMixin, AtlasOperatorMixin, bpy.types.Operator, ExportHelper
):
    """Export the active ATLAS character for an animation pipeline (shaped rest skeleton, named
    expression morph targets, baked pose correctives)"""

    bl_idname = "atlas.export_character"
    bl_label = "Export ATLAS Character"
    bl_options = {"REGISTER"}

    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx;*.glb;*.gltf;*.usd;*.usdc;*.usda", options={"HIDDEN"})
    use_scene_settings: BoolProperty(default=False, options={"SKIP_SAVE", "HIDDEN"})

    _gen = None

    @classmethod
    def poll(cls, context):
        return character.active_rig(context) is not None

    def _take_scene_settings(self, context) -> None:
        s = context.scene.atlas.export
        for name in EXPORT_SETTING_NAMES:
            setattr(self, name, getattr(s, name))
        self.preset = s.preset
        self.use_scene_settings = False

    def _extension(self) -> str:
        return ep.PRESETS[self.preset].extension[self.format] if self.preset else ".fbx"

    def check(self, context):
        """File browser: keep the extension in step with the format."""
        ext = self._extension()
        root, old = os.path.splitext(self.filepath)
        if old.lower() != ext and old.lower() not in ep.FORMAT_EXTENSIONS[self.format]:
            self.filepath = root + ext
            return True
        return False

    def invoke(self, context, event):
        if self.use_scene_settings:
            self._take_scene_settings(context)
        rig = character.active_rig(context)
        settings = ep.export_settings(self.format, self.preset or None)
        self.filename_ext = self._extension()
        last = context.scene.atlas.export.last_path
        folder = os.path.dirname(bpy.path.abspath(last)) if last else ""
        name = ep.export_file_name(rig.name if rig else "ATLAS", settings)
        if folder:
            self.filepath = os.path.join(folder, name)
        elif bpy.data.filepath:
            self.filepath = os.path.join(os.path.dirname(bpy.data.filepath), name)
        else:
            self.filepath = name
        return ExportHelper.invoke(self, context, event)

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "format")
        layout.prop(self, "preset")
        col = layout.column(heading="Animation")
        col.prop(self, "animation", text="Frame Range")
        if self.animation:
            col.prop(self, "use_scene_range")
            if not self.use_scene_range:
                col.prop(self, "frame_start")
                col.prop(self, "frame_end")
            col.prop(self, "frame_step")
        layout.prop(self, "correctives")
        col = layout.column(heading="Include")
        col.prop(self, "expressions")
        col.prop(self, "shape_targets")
        col.prop(self, "exact")
        if self.format == "USD":
            col.prop(self, "usd_points")

    def _start(self, context):
        rig = character.active_rig(context)
        if rig is None:
            raise AtlasError("select an ATLAS character to export")
        return exporter.iter_export(context, rig, self.filepath, self.format, self.preset or None, **options_from(self))

    def _done(self, context, result) -> None:
        context.scene.atlas.export.last_path = result.path
        for w in result.warnings:
            self.report({"WARNING"}, w)
        self.report(
            {"INFO"},
            f"Exported '{os.path.basename(result.path)}' ({result.bytes / 1e6:.1f} MB, "
            f"{len(result.frames)} frame{'s' if len(result.frames) != 1 else ''})",
        )

    def run(self, context):  # execute(): the whole export at once (scripts, background)
        if self.use_scene_settings:
            self._take_scene_settings(context)
        result = None
        for _frac, _msg, res in self._start(context):
            result = res or result
        self._done(context, result)
        return {"FINISHED"}

    def execute(self, context):
        if context.window is None or not self.animation:
            return super().execute(context)  # AtlasOperatorMixin: typed errors are reported
        try:
            self._gen = self._start(context)
        except AtlasError as exc:
            if RERAISE:
                raise
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return self._begin_modal(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._gen.close()  # removes the export copy and any partial file
            self._finish(context)
            self.report({"WARNING"}, "Export cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        try:
            frac, msg, res = next(self._gen)
            self._progress(context, frac, f"ATLAS export: {msg} ({int(100 * frac)}%, Esc to cancel)")
            if res is not None:
                self._finish(context)
                self._done(context, res)
                return {"FINISHED"}
            return {"RUNNING_MODAL"}
        except StopIteration:
            self._finish(context)
            return {"FINISHED"}
        except Exception as exc:
            self._finish(context)
            if RERAISE:
                raise
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


OPERATOR_CLASSES = (ATLAS_OT_export_character,)
