"""Animation-in operators: File › Import › BVH onto ATLAS Character (modal: progress, Esc cancels),
File › Import / Export › ATLAS Parameter Sequence (.npz / .json)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .. import api, character
from ..anim import bvh as anim_bvh
from ..core.errors import AtlasError
from ..drivers.correctives import bake as bake_mod
from .base import RERAISE, AtlasOperatorMixin, ModalProgressMixin

MAP_ITEMS = [
    ("AUTO", "Automatic", "The built-in map that matches the most joints of the file"),
    ("atlas", "ATLAS", "The character's own joint names (a BVH exported from an ATLAS character)"),
    ("cmu", "CMU", "CMU motion-capture BVH conversions (Hips, LowerBack, LeftUpLeg, ...)"),
    ("mixamo", "Mixamo", "Mixamo rigs (mixamorig:Hips, LeftArm, LeftHandIndex1, ...)"),
    ("FILE", "JSON File", "A joint map file (docs/animation.md)"),
]
RATE_ITEMS = [
    ("RESAMPLE", "Keep Speed", "Resample the motion to the scene's frame rate"),
    ("FRAMES", "One Frame Each", "One BVH frame per scene frame (speed follows the scene's rate)"),
    ("SET_SCENE", "Set Scene Rate", "Set the scene's frame rate to the file's, one frame each"),
]
AXES_ITEMS = [
    ("AUTO", "Automatic", "Detect the file's up and forward axes from its skeleton"),
    ("Y", "Y Up", "Y up, facing +Z (the usual BVH convention)"),
    ("Z", "Z Up", "Z up, facing -Y (BVH files written by Blender)"),
]


def _rig_poll(context) -> bool:
    return character.active_rig(context) is not None


class _BvhOptions:
    mapping: EnumProperty(name="Joint Map", items=MAP_ITEMS, default="AUTO")
    map_file: StringProperty(name="Map File", subtype="FILE_PATH", default="", description="JSON joint map")
    frame_start: IntProperty(name="Start Frame", default=1, description="Scene frame of the first imported frame")
    scale_root: BoolProperty(
        name="Scale Root Motion", default=True, description="Scale root motion by the ratio of leg lengths"
    )
    use_range: BoolProperty(name="Frame Range", default=False, description="Import only part of the file")
    first: IntProperty(name="First", default=1, min=1, description="First BVH frame (1-based)")
    last: IntProperty(name="Last", default=1, min=1, description="Last BVH frame (1-based)")
    rate: EnumProperty(name="Rate", items=RATE_ITEMS, default="RESAMPLE")
    axes: EnumProperty(name="Axes", items=AXES_ITEMS, default="AUTO")
    unit: FloatProperty(
        name="Unit (m)", default=0.0, min=0.0, description="Metres per BVH unit without root scaling (0 = automatic)"
    )
    bake: BoolProperty(name="Bake Correctives", default=True, description="Bake the pose correctives over the range")

    def import_options(self) -> anim_bvh.BvhImportOptions:
        if self.mapping == "FILE":
            if not self.map_file:
                raise AtlasError("choose a JSON joint-map file (or another joint map)")
            mapping = bpy.path.abspath(self.map_file)
        else:
            mapping = None if self.mapping == "AUTO" else self.mapping
        return anim_bvh.BvhImportOptions(
            mapping=mapping,
            frame_start=self.frame_start,
            scale_root=self.scale_root,
            source_frames=(self.first, self.last) if self.use_range else None,
            rate=self.rate,
            axes=self.axes,
            unit=self.unit or None,
        )


def _report_result(op, result) -> None:
    op.report({"INFO"}, f"Imported {result.summary()}")
    if result.unmapped_atlas_joints:
        names = ", ".join(result.unmapped_atlas_joints[:12]) + (
            " ..." if len(result.unmapped_atlas_joints) > 12 else ""
        )
        op.report({"INFO"}, f"ATLAS joints left at rest: {names}")
    if result.unused_source_joints:
        names = ", ".join(result.unused_source_joints[:12]) + (" ..." if len(result.unused_source_joints) > 12 else "")
        op.report({"WARNING"}, f"BVH joints not mapped: {names}")
    for w in result.warnings:
        op.report({"WARNING"}, w)


class ImportSteps:
    """The whole import as one step generator (import 0-70 %, bake 70-100 %) with cancel = undo."""

    def __init__(self, rig, path, options, bake: bool, context=None):
        self.rig = rig
        self.importer = anim_bvh.BvhImporter(rig, path, options, context)
        self.bake = bake and rig.atlas.has_correctives
        self._gen = self._run()
        self.result = None

    def _run(self):
        steps = self.importer.steps()
        try:  # close the importer explicitly on cancel: its cleanup must not wait for the GC
            for frac, msg in steps:
                yield (0.7 if self.bake else 1.0) * frac, f"Importing BVH: {msg}"
        finally:
            steps.close()
        self.result = self.importer.result
        if self.bake:
            bake_gen = bake_mod.iter_bake(self.rig, self.result.frame_start, self.result.frame_end)
            try:
                for frac, res in bake_gen:
                    self.result.baked_keys = res.keys
                    yield 0.7 + 0.3 * frac, "Baking pose correctives"
            except BaseException:
                bake_gen.close()
                self.result.undo()
                raise

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._gen)

    def cancel(self) -> None:
        self._gen.close()
        res = self.result or self.importer.result
        res.undo()


class ATLAS_OT_import_bvh(AtlasOperatorMixin, _BvhOptions, bpy.types.Operator, ImportHelper):
    """Retarget a BVH motion onto the active ATLAS character (new action; correctives baked)"""

    bl_idname = "atlas.import_bvh"
    bl_label = "Import BVH onto ATLAS Character"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "mapping")
        if self.mapping == "FILE":
            layout.prop(self, "map_file")
        layout.prop(self, "frame_start")
        layout.prop(self, "use_range")
        if self.use_range:
            row = layout.row(align=True)
            row.prop(self, "first")
            row.prop(self, "last")
        layout.prop(self, "rate")
        layout.prop(self, "axes")
        layout.prop(self, "scale_root")
        if not self.scale_root:
            layout.prop(self, "unit")
        layout.prop(self, "bake")

    def run(self, context):
        rig = character.active_rig(context)
        if context.window is not None and not bpy.app.background:
            # after the file browser: hand over to the modal runner (progress bar, Esc cancels)
            props = {k: getattr(self, k) for k in _BvhOptions.__annotations__}
            props["filepath"] = self.filepath
            bpy.ops.atlas.import_bvh_modal("INVOKE_DEFAULT", **props)
            return {"FINISHED"}
        steps = ImportSteps(rig, self.filepath, self.import_options(), self.bake, context)
        for _ in steps:
            pass
        _report_result(self, steps.result)
        return {"FINISHED"}


class ATLAS_OT_import_bvh_modal(ModalProgressMixin, AtlasOperatorMixin, _BvhOptions, bpy.types.Operator):
    """Import a BVH onto the active character step by step (progress in the status bar, Esc cancels)"""

    bl_idname = "atlas.import_bvh_modal"
    bl_label = "Import BVH onto ATLAS Character"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    filepath: StringProperty(subtype="FILE_PATH")
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})

    _steps = None

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):  # execute(): all at once (scripts)
        steps = ImportSteps(character.active_rig(context), self.filepath, self.import_options(), self.bake, context)
        for _ in steps:
            pass
        _report_result(self, steps.result)
        return {"FINISHED"}

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            self._steps = ImportSteps(
                character.active_rig(context), self.filepath, self.import_options(), self.bake, context
            )
        except AtlasError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return self._begin_modal(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._steps.cancel()
            self._finish(context)
            self.report({"WARNING"}, "BVH import cancelled: the character is unchanged")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        try:
            frac, msg = next(self._steps)
            self._progress(context, frac, f"{msg}: {int(100 * frac)}% (Esc to cancel)")
            return {"RUNNING_MODAL"}
        except StopIteration:
            self._finish(context)
            _report_result(self, self._steps.result)
            return {"FINISHED"}
        except Exception as exc:
            self._finish(context)
            if RERAISE:
                raise
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


class ATLAS_OT_load_params_sequence(AtlasOperatorMixin, bpy.types.Operator, ImportHelper):
    """Key an ATLAS parameter sequence (.npz / .json) onto the active character"""

    bl_idname = "atlas.load_params_sequence"
    bl_label = "Import ATLAS Parameter Sequence"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz;*.json", options={"HIDDEN"})
    identity: BoolProperty(name="Identity", default=True, description="Also apply the file's body shape and skeleton")
    allow_other_model: BoolProperty(
        name="Allow Other Model", default=False, description="Accept a sequence written for another model of equal size"
    )
    set_scene_rate: BoolProperty(name="Set Scene Rate", default=False, description="Use the file's frame rate")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        res = api.load_params_sequence(
            character.active_rig(context),
            self.filepath,
            identity=self.identity,
            allow_other_model=self.allow_other_model,
            set_scene_rate=self.set_scene_rate,
        )
        self.report(
            {"INFO"}, f"Keyed frames {res.frame_start}..{res.frame_end} ({', '.join(res.animated) or 'static'})"
        )
        for w in res.warnings:
            self.report({"WARNING"}, w)
        return {"FINISHED"}


class ATLAS_OT_save_params_sequence(AtlasOperatorMixin, bpy.types.Operator, ExportHelper):
    """Write the active character's parameters over a frame range to an ATLAS parameter sequence"""

    bl_idname = "atlas.save_params_sequence"
    bl_label = "Export ATLAS Parameter Sequence"
    bl_options = {"REGISTER"}

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz;*.json", options={"HIDDEN"})
    file_format: EnumProperty(
        name="Format", items=[("NPZ", "NumPy (.npz)", ""), ("JSON", "JSON (.json)", "")], default="NPZ"
    )
    frame_start: IntProperty(name="Start", default=-1, description="First frame (-1 = the scene's start)")
    frame_end: IntProperty(name="End", default=-1, description="Last frame (-1 = the scene's end)")
    identity: BoolProperty(name="Identity", default=True, description="Include body shape and skeleton")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def check(self, context):
        ext = ".json" if self.file_format == "JSON" else ".npz"
        if self.filename_ext != ext:
            self.filename_ext = ext
        return super().check(context)

    def run(self, context):
        s = context.scene
        start = s.frame_start if self.frame_start < 0 else self.frame_start
        end = s.frame_end if self.frame_end < 0 else self.frame_end
        seq = api.save_params_sequence(character.active_rig(context), self.filepath, start, end, self.identity)
        self.report({"INFO"}, f"Wrote {seq.num_frames} frames to {self.filepath}")
        return {"FINISHED"}


OPERATOR_CLASSES = (
    ATLAS_OT_import_bvh,
    ATLAS_OT_import_bvh_modal,
    ATLAS_OT_load_params_sequence,
    ATLAS_OT_save_params_sequence,
)
