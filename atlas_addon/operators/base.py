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
