"""Add-on preferences. ``bl_idname`` must be the add-on's root module name, which depends on how the
add-on is installed (``bl_ext.<repo>.<id>`` as an extension, ``atlas_addon`` from a checkout), so it
is derived at register time; code reading preferences tolerates their absence (bpy-module tests)."""

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty


def root_package() -> str:
    pkg = __package__ or "atlas_addon"
    if pkg.endswith(".atlas_addon"):
        return pkg[: -len(".atlas_addon")]
    return pkg


class ATLAS_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = "atlas_addon"  # replaced by root_package() in registration.register()

    default_model_path: StringProperty(
        name="Default Model File",
        subtype="FILE_PATH",
        description="ATLAS model file used when a character names none (empty = the built-in body)",
    )
    shape_sliders: IntProperty(
        name="Body Sliders Shown",
        default=10,
        min=1,
        max=200,
        description="Surface shape sliders shown before 'Show All'",
    )
    show_debug: BoolProperty(
        name="Developer Extras",
        default=False,
        description="Show fingerprints, driver counts and rebuild tools in the panel",
    )

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "default_model_path")
        layout.prop(self, "shape_sliders")
        layout.prop(self, "show_debug")


def get_preferences():
    """The preferences instance, or None when the add-on is not enabled through Blender (bpy module)."""
    try:
        addon = bpy.context.preferences.addons.get(ATLAS_AP_preferences.bl_idname)
    except AttributeError:
        return None
    return addon.preferences if addon is not None else None
