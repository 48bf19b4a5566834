"""Single-image fitting in Blender (issue 12; docs/fitting.md): the Workbench mask renderer
(:mod:`.render`), image reading (:mod:`.images`), the optional MediaPipe detector (:mod:`.detect`)
and the fit job that binds the bpy-free solver (``core.fitting``) to a character (:mod:`.job`)."""
