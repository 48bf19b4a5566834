"""Operators (``atlas.*``)."""

from .character_ops import OPERATOR_CLASSES

__all__ = ["OPERATOR_CLASSES"]
