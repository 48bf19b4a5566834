"""Rig generation: materialise a :class:`~atlas_addon.core.rigplan.RigPlan` in Blender.

* :mod:`.builder`: mode-grouped passes (armature + all edit bones in one Edit-mode pass, pose
  settings, body mesh + vertex groups + shape keys, parameters, drivers).
* :mod:`.character`: finding characters, their model and body, and reading/writing parameters.
"""
