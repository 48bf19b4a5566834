"""Blender extension entry point (the zip root). Forwards to the ``atlas_addon`` package.

No bpy import at module level; the add-on package is imported lazily by register().
"""


def register() -> None:
    from .atlas_addon import register as _register

    _register()


def unregister() -> None:
    from .atlas_addon import unregister as _unregister

    _unregister()
