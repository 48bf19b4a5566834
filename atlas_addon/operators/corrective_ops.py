"""Pose-corrective operators: bake a frame range (modal, progress, Esc cancels) and clear a bake."""

import bpy
from bpy.props import IntProperty

from .. import character
from ..core.errors import AtlasError
from ..drivers.correctives import bake as bake_mod
from .base import RERAISE, AtlasOperatorMixin, ModalProgressMixin


def _poll(context) -> bool:
    rig = character.active_rig(context)
    return rig is not None and rig.atlas.has_correctives


class ATLAS_OT_bake_correctives(ModalProgressMixin, AtlasOperatorMixin, bpy.types.Operator):
    """Bake the live pose correctives of a frame range into keyframed shape keys (for FBX/glTF/USD export)"""

    bl_idname = "atlas.bake_correctives"
    bl_label = "Bake Pose Correctives"
    bl_options = {"REGISTER", "UNDO"}

    frame_start: IntProperty(name="Start", default=-1, description="First frame (-1 = the scene's start)")
    frame_end: IntProperty(name="End", default=-1, description="Last frame (-1 = the scene's end)")
    step: IntProperty(name="Step", default=1, min=1)

    _gen = None

    @classmethod
    def poll(cls, context):
        return _poll(context)

    def _range(self, context):
        s = context.scene
        start = s.frame_start if self.frame_start < 0 else self.frame_start
        end = s.frame_end if self.frame_end < 0 else self.frame_end
        return start, end

    def run(self, context):  # execute(): the whole range at once (scripts, headless)
        rig = character.active_rig(context)
        start, end = self._range(context)
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            res = bake_mod.bake(
                rig,
                start,
                end,
                self.step,
                verbose=bpy.app.background,
                progress=lambda frac, _res: wm.progress_update(int(100 * frac)),
            )
        finally:
            wm.progress_end()
        self.report({"INFO"}, f"Baked {res.frames} frames into {res.keys} corrective keys")
        return {"FINISHED"}

    def invoke(self, context, event):
        if context.window is None:  # no event loop (background): run synchronously
            return self.execute(context)
        rig = character.active_rig(context)
        start, end = self._range(context)
        try:
            self._gen = bake_mod.iter_bake(rig, start, end, self.step)
        except AtlasError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return self._begin_modal(context)

    def modal(self, context, event):
        if event.type == "ESC":
            self._gen.close()  # removes the partial bake
            self._finish(context)
            self.report({"WARNING"}, "Corrective bake cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        try:
            frac, _res = next(self._gen)
            self._progress(context, frac, f"Baking pose correctives: {int(100 * frac)}% (Esc to cancel)")
            return {"RUNNING_MODAL"}
        except StopIteration:
            self._finish(context)
            self.report({"INFO"}, "Pose correctives baked")
            return {"FINISHED"}
        except Exception as exc:
            self._finish(context)
            if RERAISE:
                raise
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


class ATLAS_OT_clear_baked_correctives(AtlasOperatorMixin, bpy.types.Operator):
    """Remove baked corrective keys; live pose correctives resume"""

    bl_idname = "atlas.clear_baked_correctives"
    bl_label = "Clear Baked Correctives"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        rig = character.active_rig(context)
        return rig is not None and rig.atlas.correctives_baked

    def run(self, context):
        n = bake_mod.clear_baked(character.active_rig(context))
        self.report({"INFO"}, f"Removed {n} baked corrective keys")
        return {"FINISHED"}


OPERATOR_CLASSES = (ATLAS_OT_bake_correctives, ATLAS_OT_clear_baked_correctives)
