"""Operator base: typed errors become ``self.report({'ERROR'})`` + CANCELLED, never an exception
into Blender. Tests set :data:`RERAISE` (or ``ATLAS_RERAISE=1``) to see the real traceback."""

import os

from ..core.errors import AtlasError
from ..log import capture_reports, get_logger

log = get_logger(__name__)

RERAISE = os.environ.get("ATLAS_RERAISE", "") == "1"


class AtlasOperatorMixin:
    """Subclasses implement ``run(context) -> set``; ``execute`` wraps it."""

    def run(self, context):  # pragma: no cover - abstract
        raise NotImplementedError

    def execute(self, context):
        try:
            with capture_reports() as buf:
                result = self.run(context)
            for kind, msg in buf.records:  # warnings logged by the core/rig layers
                self.report({kind}, msg)
            return result
        except AtlasError as exc:
            if RERAISE:
                raise
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except Exception as exc:
            log.exception("operator %s failed", getattr(self, "bl_idname", type(self).__name__))
            if RERAISE:
                raise
            self.report({"ERROR"}, f"{type(exc).__name__}: {exc}")
            return {"CANCELLED"}


class ModalProgressMixin:
    """The window-manager plumbing of the modal operators (bake, BVH import, export, fit): a timer that
    steps the work, the progress bar and the status-bar text, and their removal however the work ends.
    Subclasses keep their own ``modal`` (what one step is, what Esc undoes)."""

    _timer = None

    def _begin_modal(self, context, fraction: float = 0.0) -> set:
        wm = context.window_manager
        wm.progress_begin(0, 100)
        if fraction:
            wm.progress_update(int(100 * fraction))
        self._timer = wm.event_timer_add(0.001, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _progress(self, context, fraction: float, text: str) -> None:
        context.window_manager.progress_update(int(100 * fraction))
        if context.workspace is not None:
            context.workspace.status_text_set(text)

    def _finish(self, context) -> None:
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
