"""Image fitting (Blender glue). The solver lives in atlas_addon.core; this layer is filled by the fitting work."""
