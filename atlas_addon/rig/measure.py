"""Measurement targets on a character (``Object.atlas.measure_targets``) and solving to them.

The targets are plain settings on the armature object (one item per measurement the model can
take, ``use`` + ``value`` in cm); :func:`solve` meets the enabled ones with
:func:`atlas_addon.core.measure.solve_measurements` and writes the new identity (skeleton latents,
attribute offsets, shape) with :func:`atlas_addon.character.set_params`; pose, expressions and
transform are kept. The summary of the last solve is kept on the object for the panel.
"""

from __future__ import annotations

import numpy as np

from .. import character
from ..core.errors import ParamsError
from ..core.measure import SolveReport, measure, measurer_for, solve_measurements

__all__ = ["fill_targets", "solve", "targets_from_current", "targets_of"]

HOLD = {"NONE": None, "GIRTHS": "girths", "ALL": "all"}


def fill_targets(rig, model) -> None:
    """One target item per measurement of the model (kept values survive; order = the table's)."""
    names = list(measurer_for(model).names)
    coll = rig.atlas.measure_targets
    if [t.name for t in coll] == names:
        return
    old = {t.name: (t.use, t.value) for t in coll}
    coll.clear()
    current = measure(model, character.get_params(rig, model)).cm()
    for n in names:
        item = coll.add()
        item.name = n
        use, value = old.get(n, (False, round(current.get(n, 0.0), 1)))
        item.use, item.value = use, value


def targets_of(rig) -> dict[str, float]:
    """The enabled targets in metres."""
    return {t.name: 0.01 * t.value for t in rig.atlas.measure_targets if t.use}


def targets_from_current(rig, only_unused: bool = False) -> None:
    """Set the target values to the character's current measurements (cm, one decimal)."""
    model = character.model_for(rig)
    fill_targets(rig, model)
    current = measure(model, character.get_params(rig, model)).cm()
    for t in rig.atlas.measure_targets:
        if only_unused and t.use:
            continue
        t.value = round(current.get(t.name, t.value), 1)


def solve(rig, targets: dict[str, float] | None = None, hold=None) -> SolveReport:
    """Meet ``targets`` (name -> metres; default: the enabled targets on the rig) and apply the new
    identity. ``hold``: None/"girths"/"all"/names (default: the rig's ``measure_hold`` setting)."""
    model = character.model_for(rig)
    if targets is None:
        targets = targets_of(rig)
        if hold is None:
            hold = HOLD.get(rig.atlas.measure_hold)
    if not targets:
        raise ParamsError("no measurement target given (tick at least one target)")
    p = character.get_params(rig, model)
    report = solve_measurements(model, p, targets, hold=hold)
    q = report.params
    if not (np.isfinite(q.skeleton).all() and np.isfinite(q.shape).all() and np.isfinite(q.skeletal_attributes).all()):
        raise ParamsError("the measurement solve produced non-finite parameters (nothing changed)")
    character.set_params(rig, q, model, pose=False, transform=False)
    rig.atlas.preset = ""
    rig.atlas.measure_report = " | ".join(report.lines()) if not report.all_reached else report.message()
    return report
