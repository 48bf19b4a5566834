"""Rig generation: materialise a :class:`~atlas_addon.core.rigplan.RigPlan` in Blender.

:mod:`.builder` runs named stages (plan, armature, all edit bones in one Edit-mode pass, pose
settings, body mesh, vertex groups, shape keys, parameters, drivers, corrective sink, finish) as one
transaction: a build that fails at any stage leaves the scene as it was. What a
character *is* once built (finding its body and model, reading/writing parameters) lives in
:mod:`atlas_addon.character`, shared by every layer.
"""
