"""What drives a built body in Blender.

* :mod:`.native`: Blender's own drivers of a character (simple expressions only, so files work with
  auto-run off), materialised from :func:`atlas_addon.core.driverplan.plan_drivers`: the shape keys
  reading the Key's parameter mirror.
* :mod:`.identity`: the handlers that keep the applied identity (the mirror, the static pose-bone
  channels) equal to the parameters — animated, scripted or edited — outside the per-pose path;
  :mod:`.stage`: the hidden identity stage where the shape keys are blended once per identity
  change; :mod:`.migrate`: characters saved by older versions brought to this layout;
  :mod:`.duplicates`: linked duplicates made characters of their own; :mod:`.handlers`: what their
  persistent handlers share (re-entrancy guard, the render rule, the updated datablocks);
  :mod:`.node_groups`: the versioned Geometry Nodes groups of the stage and the corrective sink.
* :mod:`.correctives`: the live sparse non-linear pose correctives: the persistent handlers that
  evaluate them (:mod:`.correctives.evaluator`), where the offsets go (:mod:`.correctives.sink`:
  a Geometry Nodes helper attribute or the ``ATLAS_corrective`` shape key) and the bake to keyframed
  shape keys (:mod:`.correctives.bake`).

Imports go one way: ``drivers`` uses :mod:`atlas_addon.character`, :mod:`atlas_addon.bridge` and
:mod:`atlas_addon.core`; it never imports the generator (:mod:`atlas_addon.rig`), which installs it.
"""
