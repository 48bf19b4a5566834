"""What every persistent handler of a built body shares (:mod:`.identity`, :mod:`.correctives.evaluator`):
a re-entrancy guard that never lets an exception into Blender, the rule for writing from a render,
and the set of datablocks an update evaluated.
"""

from __future__ import annotations

import logging

import bpy

from ..log import log_once


class Guard:
    """Runs a handler body once at a time (a write inside it may start a nested update, which must
    not run the body again) and logs, once, whatever it raises instead of raising into Blender."""

    def __init__(self, log: logging.Logger, key: str, message: str):
        self.busy = False
        self._log, self._key, self._message = log, key, message

    def __call__(self, fn, *args) -> None:
        if self.busy:
            return
        self.busy = True
        try:
            fn(*args)
        except Exception:  # noqa: BLE001 - never raise into Blender
            log_once(self._log, self._key, self._message, exc_info=True)
        finally:
            self.busy = False


def may_write(scene, depsgraph, log: logging.Logger, key: str, what: str) -> bool:
    """Not from a render started in the UI without *Render › Lock Interface*: Blender renders on
    another thread then. Background renders (and every other update) write. ``what`` names what is
    not written, for the one warning."""
    ui_render = depsgraph is not None and depsgraph.mode == "RENDER" and not bpy.app.background
    if ui_render and not scene.render.use_lock_interface:
        log_once(
            log,
            key,
            f"ATLAS: {what} while rendering from the UI without Render > Lock Interface "
            "(Blender renders on another thread); enable it.",
            level=logging.WARNING,
        )
        return False
    return True


def updated_ids(depsgraph) -> set[int] | None:
    """``session_uid`` of every original datablock the depsgraph update evaluated (None: unknown)."""
    if depsgraph is None:
        return None
    out = set()
    for u in depsgraph.updates:
        orig = u.id.original
        if orig is not None:
            out.add(orig.session_uid)
    return out
