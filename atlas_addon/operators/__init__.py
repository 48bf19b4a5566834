"""Operators (``atlas.*``)."""

from . import anim_ops, artist_ops, character_ops, corrective_ops, export_ops, fit_ops

OPERATOR_CLASSES = (
    *character_ops.OPERATOR_CLASSES,
    *corrective_ops.OPERATOR_CLASSES,
    *anim_ops.OPERATOR_CLASSES,
    *export_ops.OPERATOR_CLASSES,
    *artist_ops.OPERATOR_CLASSES,
    *fit_ops.OPERATOR_CLASSES,  # single-image fitting (issue 12)
)

__all__ = ["OPERATOR_CLASSES"]
