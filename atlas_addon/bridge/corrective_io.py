"""Bulk reads and writes of the live-corrective evaluator (the hot path).

* pose: ``pose.bones.foreach_get("matrix_basis" | "matrix")`` into one preallocated float32
  buffer (16 floats per bone, column-major);
* corrective key: ``ShapeKey.points.foreach_set("co")`` (a raw memcpy path, ~0.01 ms at 13.7k
  vertices, against ~2 ms through ``ShapeKey.data``), then ``Key.update_tag()`` — without the tag
  Blender silently keeps evaluating the old coordinates.
"""

from __future__ import annotations

import numpy as np

from .mesh_io import key_points

__all__ = [
    "key_points",
    "read_bone_matrices",
    "read_key_coordinates",
    "read_point_vectors",
    "write_key_coordinates",
    "write_point_vectors",
]


def read_key_coordinates(kb, out: np.ndarray | None = None) -> np.ndarray:
    pts = key_points(kb)
    if out is None:
        out = np.empty(len(pts) * 3, dtype=np.float32)
    pts.foreach_get("co", out)
    return out


def write_key_coordinates(key, kb, flat: np.ndarray) -> None:
    """Write flat float32 (3V,) coordinates into ``kb`` and tag its Key datablock ``key``."""
    key_points(kb).foreach_set("co", flat)
    key.update_tag()


def read_bone_matrices(armature, prop: str, out: np.ndarray) -> np.ndarray:
    """``prop`` = "matrix" (armature space, evaluated) or "matrix_basis" (local channels)."""
    armature.pose.bones.foreach_get(prop, out)
    return out


def write_point_vectors(mesh, attribute: str, flat: np.ndarray) -> None:
    """Write flat float32 (3V,) values into a FLOAT_VECTOR point attribute and tag the mesh."""
    mesh.attributes[attribute].data.foreach_set("vector", flat)
    mesh.update_tag()


def read_point_vectors(mesh, attribute: str, out: np.ndarray | None = None) -> np.ndarray:
    """Flat float32 (3V,) values of a FLOAT_VECTOR point attribute."""
    if out is None:
        out = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.attributes[attribute].data.foreach_get("vector", out)
    return out
