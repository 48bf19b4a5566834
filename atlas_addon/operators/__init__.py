"""Operators (``atlas.*``)."""

from . import character_ops, corrective_ops, export_ops

OPERATOR_CLASSES = (*character_ops.OPERATOR_CLASSES, *corrective_ops.OPERATOR_CLASSES, *export_ops.OPERATOR_CLASSES)
MENUS = export_ops.MENUS

__all__ = ["MENUS", "OPERATOR_CLASSES"]
