"""Single-image fitting operators: Fit (modal, progress bar and stage names, Esc cancels and
leaves everything as before, one undo step) and Use Fit Camera."""

import bpy

from .. import api, character
from ..core.errors import AtlasError
from ..core.fitting import focal_mm_to_px
from ..fit import images
from .base import RERAISE, AtlasOperatorMixin, ModalProgressMixin


def _request(context):
    """(image, mask, keypoints, focal_px) from the Fit panel settings."""
    s = context.scene.atlas.fit
    image = bpy.path.abspath(s.image_path) if s.image_path else ""
    mask = bpy.path.abspath(s.mask_path) if s.mask_path else None
    kp = bpy.path.abspath(s.keypoints_path) if s.keypoints_path else None
    focal = None
    if not s.estimate_focal and image:
        w, h = images.image_size(image)
        focal = focal_mm_to_px(s.focal_mm, w, h)
    return image, mask, kp, focal


class ATLAS_OT_fit_image(ModalProgressMixin, AtlasOperatorMixin, bpy.types.Operator):
    """Fit the active character (or a new one) to the photo: skeleton and pose from keypoints,
    surface shape from the mask; sets up ATLAS_fit_camera. Esc cancels"""

    bl_idname = "atlas.fit_image"
    bl_label = "Fit to Image"
    bl_options = {"REGISTER", "UNDO"}

    _gen = None

    @classmethod
    def poll(cls, context):
        return bool(context.scene.atlas.fit.image_path)

    def _start(self, context):
        image, mask, kp, focal = _request(context)
        rig = character.active_rig(context)
        return api.iter_fit_image(rig, image, mask, kp, focal, scene=context.scene)

    def run(self, context):  # execute(): synchronous (scripts, background mode)
        gen = self._start(context)
        try:
            while True:
                next(gen)
        except StopIteration as stop:
            res = stop.value
        self._report_done(res)
        return {"FINISHED"}

    def _report_done(self, res):
        iou = "—" if res.mask_iou is None else f"{res.mask_iou:.3f}"
        self.report({"INFO"}, f"Fit done in {res.seconds:.1f} s: {res.keypoint_error_px:.1f} px, mask IoU {iou}")
        for note in res.notes:
            self.report({"INFO"}, note)

    def invoke(self, context, event):
        if context.window is None:  # no event loop (background): run synchronously
            return self.execute(context)
        try:
            self._gen = self._start(context)
            step = next(self._gen)  # input errors surface here, before anything runs
        except AtlasError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except StopIteration:  # pragma: no cover - a fit always yields
            return {"CANCELLED"}
        return self._begin_modal(context, step.fraction)

    def modal(self, context, event):
        if event.type == "ESC":
            self._gen.close()  # closes the renderer; nothing was written
            self._finish(context)
            self.report({"WARNING"}, "Fit cancelled; nothing changed")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        try:
            step = next(self._gen)
            self._progress(
                context,
                step.fraction,
                f"ATLAS fit: {step.stage} — {step.message} ({int(100 * step.fraction)}%, Esc to cancel)",
            )
            return {"RUNNING_MODAL"}
        except StopIteration as stop:
            self._finish(context)
            self._report_done(stop.value)
            return {"FINISHED"}
        except Exception as exc:
            self._gen.close()
            self._finish(context)
            if RERAISE:
                raise
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


class ATLAS_OT_fit_use_camera(AtlasOperatorMixin, bpy.types.Operator):
    """Make the character's fit camera the scene camera and set the render resolution to the photo's"""

    bl_idname = "atlas.fit_use_camera"
    bl_label = "Use Fit Camera"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        rig = character.active_rig(context)
        return rig is not None and rig.atlas.fit.has_fit and rig.atlas.fit.camera is not None

    def run(self, context):
        api.use_fit_camera(character.active_rig(context), context.scene)
        return {"FINISHED"}


OPERATOR_CLASSES = (ATLAS_OT_fit_image, ATLAS_OT_fit_use_camera)
