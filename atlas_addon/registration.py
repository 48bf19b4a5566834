"""The one place that knows every bpy class of the add-on.

``register()`` registers :data:`CLASSES` in order (PropertyGroups → preferences → operators →
panels), adds the pointer properties, the persistent handlers and the File › Export menu entry;
``unregister()`` is its exact reverse. Register → unregister → register in one process leaves nothing behind (tested).
"""

import bpy

from . import character, operators, preferences, props, ui
from .drivers.correctives import evaluator
from .log import get_logger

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
def _on_load_post(*_args):
    """After a file load: drop runtime caches keyed by object pointers (cheap, never raises)."""
    try:
        from .ui import panels

        character.clear_caches()
        panels.clear_caches()
        props.clear_preset_cache()
    except Exception:
        log.exception("ATLAS load_post handler failed")


HANDLERS = (
    (bpy.app.handlers.load_post, _on_load_post),
    # live pose correctives (atlas_addon/drivers/correctives/evaluator.py)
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
    for menu, fn in operators.MENUS:
        menu.append(fn)
    _registered = True


def unregister() -> None:
    global _registered
    if not _registered:
        return
    for menu, fn in reversed(operators.MENUS):
        menu.remove(fn)
    for handler_list, fn in reversed(HANDLERS):
        while fn in handler_list:
            handler_list.remove(fn)
    for owner, attr, _group in reversed(POINTERS):
        if hasattr(owner, attr):
            delattr(owner, attr)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    character.clear_caches()
    evaluator.clear()
    _registered = False
