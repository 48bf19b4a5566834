"""Native drivers of a character (:mod:`.apply`), built from :func:`atlas_addon.core.driverplan.plan_drivers`.

Hook point for the live pose-corrective evaluator (a future ``evaluator.py`` here): every character
has exactly one corrective shape key, :data:`atlas_addon.core.rigplan.CORRECTIVE_KEY`
(``ATLAS_corrective``, value 1, locked, all-zero offsets, muted when ``Object.atlas.correctives`` is
off). The evaluator finds it with :func:`atlas_addon.rig.character.corrective_key`, reads the
armature-space pose matrices with ``pose.bones.foreach_get("matrix")`` (what
:class:`atlas_addon.core.live.LiveCorrectives` consumes) and writes Basis + offsets with
:func:`atlas_addon.rig.character.write_corrective_offsets` (foreach_set + ``update_tag``). Its
handlers are registered in ``registration.py`` next to ``HANDLERS``.
"""
