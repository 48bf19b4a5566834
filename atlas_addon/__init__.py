"""ATLAS body model for Blender.

This package never imports bpy at module level: ``atlas_addon.core`` (the model maths) and
``atlas_addon.log`` work in plain Python. Blender entry points are :func:`register` and
:func:`unregister`, which import the Blender layers lazily.
"""

__version__ = "0.1.0"


def register() -> None:
    from . import registration

    registration.register()


def unregister() -> None:
    from . import registration

    registration.unregister()
