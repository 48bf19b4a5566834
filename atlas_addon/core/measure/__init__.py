"""Body measurements and a body "by the tape" (no bpy).

* :mod:`.definitions` — what is measured, as data (lengths, girths, the joint roles and landmarks);
* :mod:`.geometry` — plane sections and tape-measure (convex hull) girths;
* :mod:`.measurer` — :class:`Measurer`: the table resolved on a model, values and analytic Jacobians;
* :mod:`.solver` — :func:`solve_measurements`: identity parameters that meet measurement targets.

``measure(model, params)`` is the cached one-call entry point (used by the panel and the API).
"""

from .definitions import GIRTHS, LENGTHS, MEASUREMENT_NAMES, label, unit_kind
from .measurer import _MEASURERS as _MEASURERS  # the registry cache (tests look at it)
from .measurer import Evaluation, Loop, Measurements, Measurer, measure, measurer_for, skeleton_key
from .solver import SolveReport, TargetResult, parse_targets, solve_measurements

__all__ = [
    "GIRTHS",
    "LENGTHS",
    "MEASUREMENT_NAMES",
    "Evaluation",
    "Loop",
    "Measurements",
    "Measurer",
    "SolveReport",
    "TargetResult",
    "label",
    "measure",
    "measurer_for",
    "parse_targets",
    "skeleton_key",
    "solve_measurements",
    "unit_kind",
]
