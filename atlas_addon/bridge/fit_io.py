"""Bulk data for single-image fitting: image pixels and the triangle-id mesh of the mask renderer.

Kept apart from :mod:`.mesh_io` so the fitting glue touches no shared bridge module.
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = ["create_id_mesh", "image_pixels", "new_image", "write_vertices"]


def image_pixels(image: bpy.types.Image) -> np.ndarray:
    """(H, W, C) float32 pixels of an image, **top row first** (Blender stores bottom-up)."""
    w, h = image.size
    c = image.channels
    buf = np.empty(w * h * c, dtype=np.float32)
    image.pixels.foreach_get(buf)
    return buf.reshape(h, w, c)[::-1].copy()


def new_image(name: str, rgba: np.ndarray) -> bpy.types.Image:
    """A new float RGBA image from (H, W, 4) float pixels (top row first)."""
    h, w = rgba.shape[:2]
    img = bpy.data.images.new(name, width=w, height=h, alpha=True, float_buffer=False)
    img.pixels.foreach_set(np.ascontiguousarray(rgba[::-1], dtype=np.float32).reshape(-1))
    return img


def create_id_mesh(name: str, vertices: np.ndarray, triangles: np.ndarray) -> bpy.types.Mesh:
    """Triangle mesh whose polygon i is ``triangles[i]``, with a CORNER byte-colour attribute
    ``atlas_id`` holding ``i + 1`` in 24 bits (r = low byte) as sRGB bytes: Workbench (flat light,
    vertex colours, Standard view transform, no AA, no dither) writes those bytes unchanged."""
    v = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    t = np.ascontiguousarray(triangles, dtype=np.int32).reshape(-1, 3)
    me = bpy.data.meshes.new(name)
    me.vertices.add(v.shape[0])
    me.vertices.foreach_set("co", v.reshape(-1))
    me.loops.add(t.size)
    me.loops.foreach_set("vertex_index", t.reshape(-1))
    me.polygons.add(t.shape[0])
    me.polygons.foreach_set("loop_start", np.arange(0, t.size, 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(t.shape[0], 3, dtype=np.int32))
    me.update(calc_edges=True)
    ids = np.arange(1, t.shape[0] + 1, dtype=np.int64)
    rgb = np.stack([ids & 255, (ids >> 8) & 255, (ids >> 16) & 255], axis=1).astype(np.float32) / 255.0
    corner = np.repeat(np.column_stack([rgb, np.ones(t.shape[0], dtype=np.float32)]), 3, axis=0)
    attr = me.color_attributes.new("atlas_id", "BYTE_COLOR", "CORNER")
    attr.data.foreach_set("color_srgb", np.ascontiguousarray(corner, dtype=np.float32).reshape(-1))
    me.color_attributes.active_color = attr
    me.color_attributes.render_color_index = me.color_attributes.active_color_index
    return me


def write_vertices(mesh: bpy.types.Mesh, vertices: np.ndarray) -> None:
    mesh.vertices.foreach_set("co", np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1))
    mesh.update()
