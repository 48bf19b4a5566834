"""The one place that knows every bpy class of the add-on.

``register()`` registers :data:`CLASSES` in order (PropertyGroups → preferences → operators →
panels), adds the pointer properties, the persistent handlers and the File › Export menu entry;
``unregister()`` is its exact reverse and drops every runtime cache. Register → unregister →
register in one process leaves nothing behind (tested). :func:`on_reset` is the only handler that clears caches
(:mod:`atlas_addon.core.caches`: BLEND caches on load, undo and redo).
"""

import bpy

from . import operators, preferences, props, ui
from .core import caches
from .drivers import identity, migrate
from .drivers.correctives import evaluator, sink
from .log import get_logger, reset_log_once

log = get_logger(__name__)

CLASSES = (
    *props.PROPERTY_CLASSES,
    preferences.ATLAS_AP_preferences,
    *operators.OPERATOR_CLASSES,
    *ui.PANEL_CLASSES,
)

POINTERS = (
    (bpy.types.Object, "atlas", props.ATLAS_PG_character),
    (bpy.types.Scene, "atlas", props.ATLAS_PG_scene),
)


@bpy.app.handlers.persistent
def on_reset(*_args):
    """load_pre / load_post / undo_post / redo_post: drop the BLEND caches, whose entries may describe
    replaced datablocks (cheap, never raises)."""
    try:
        caches.clear(caches.Lifetime.BLEND)
    except Exception:
        log.exception("ATLAS cache reset failed")


@bpy.app.handlers.persistent
def on_load_post(*_args):
    """After a load: migrate characters saved by an older add-on (drivers/migrate.py), remove the
    hidden helpers and stages of characters deleted before the file was saved (one pass over the
    objects) and forget which character problems were reported (a new file's characters are
    reported anew). Never raises."""
    try:
        reset_log_once("health:")
        reset_log_once("body-pointer:")
        migrate.migrate_all()
        sink.remove_orphans()
    except Exception:
        log.exception("ATLAS load clean-up failed")


HANDLERS = (
    *((getattr(bpy.app.handlers, name), on_reset) for name in ("load_pre", "load_post", "undo_post", "redo_post")),
    (bpy.app.handlers.load_post, on_load_post),
    # the identity applied where pose changes do not reach (atlas_addon/drivers/identity.py), before
    # the live pose correctives (atlas_addon/drivers/correctives/evaluator.py)
    *((getattr(bpy.app.handlers, name), fn) for name, fn in identity.HANDLERS),
    *((getattr(bpy.app.handlers, name), fn) for name, fn in evaluator.HANDLERS),
)

_registered = False


def register() -> None:
    global _registered
    if _registered:
        return
    preferences.ATLAS_AP_preferences.bl_idname = preferences.root_package()
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    for owner, attr, group in POINTERS:
        setattr(owner, attr, bpy.props.PointerProperty(type=group))
    for handler_list, fn in HANDLERS:
        if fn not in handler_list:
            handler_list.append(fn)
    for menu, fn in ui.MENUS:
        getattr(bpy.types, menu).append(fn)
    _registered = True


def unregister() -> None:
    global _registered
    if not _registered:
        return
    for menu, fn in reversed(ui.MENUS):
        getattr(bpy.types, menu).remove(fn)
    for handler_list, fn in reversed(HANDLERS):
        while fn in handler_list:
            handler_list.remove(fn)
    for owner, attr, _group in reversed(POINTERS):
        if hasattr(owner, attr):
            delattr(owner, attr)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    caches.clear()
    _registered = False
