"""Mesh bulk data via foreach_get/foreach_set.

Measured on the 13.4k-vertex default-body size (bpy 5.0.1, 2 cores): vertex groups through
``VertexGroup.add(indices, weight)`` batched per (joint, identical weight) ≈ 50 ms for ~32k
influences; the alternative (one float attribute per joint converted with
``geometry.attribute_convert``) costs ≈ 170 ms and writes explicit zero weights, so the batched
``add`` is the fastest available bulk path (there is no foreach access to deform weights).
"""

from __future__ import annotations

import bpy
import numpy as np

__all__ = [
    "add_shape_keys",
    "create_mesh",
    "evaluated_vertices",
    "key_points",
    "read_id_array",
    "read_shape_key_coordinates",
    "set_vertex_groups",
    "write_id_array",
]


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32).reshape(-1)


def _i32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int32).reshape(-1)


def key_points(kb):
    """Coordinates collection of a shape key: ``points`` (Blender 5.0+, a fast bulk path:
    0.035 ms vs 1.76 ms for ``data`` at 13.9k vertices) or ``data`` on older versions."""
    return kb.points if hasattr(kb, "points") else kb.data


def create_mesh(
    name: str,
    vertices: np.ndarray,
    sizes: np.ndarray,
    corners: np.ndarray,
    uvs: np.ndarray | None = None,
    smooth: bool = True,
) -> bpy.types.Mesh:
    """A new mesh from (V, 3) vertices and polygons given as sizes (P,) and corner vertices (C,)."""
    me = bpy.data.meshes.new(name)
    V = int(vertices.shape[0])
    sizes = _i32(sizes)
    corners = _i32(corners)
    me.vertices.add(V)
    me.vertices.foreach_set("co", _f32(vertices))
    me.loops.add(corners.size)
    me.loops.foreach_set("vertex_index", corners)
    me.polygons.add(sizes.size)
    starts = np.zeros(sizes.size, dtype=np.int32)
    np.cumsum(sizes[:-1], out=starts[1:])
    me.polygons.foreach_set("loop_start", starts)
    me.update(calc_edges=True)
    if uvs is not None:
        layer = me.uv_layers.new(name="UVMap")
        layer.uv.foreach_set("vector", _f32(uvs))
    if smooth:
        me.shade_smooth()
    me.validate(clean_customdata=False)
    return me


def add_shape_keys(obj: bpy.types.Object, specs, coordinates) -> list[bpy.types.ShapeKey]:
    """Add shape keys in order. ``specs`` have name/slider_min/slider_max/value/lock_shape;
    ``coordinates(spec)`` returns absolute (V, 3) coordinates (None = same as the basis)."""
    keys = []
    for spec in specs:
        kb = obj.shape_key_add(name=spec.name, from_mix=False)
        if kb.name != spec.name:
            kb.name = spec.name
        kb.slider_min = spec.slider_min
        kb.slider_max = spec.slider_max
        co = coordinates(spec)
        if co is not None:
            key_points(kb).foreach_set("co", _f32(co))
        kb.value = spec.value
        kb.lock_shape = bool(spec.lock_shape)
        keys.append(kb)
    if obj.data.shape_keys is not None:
        obj.data.shape_keys.use_relative = True
        obj.data.shape_keys.update_tag()
    obj.data.update()
    return keys


def read_shape_key_coordinates(mesh: bpy.types.Mesh, name: str) -> np.ndarray:
    kb = mesh.shape_keys.key_blocks[name]
    pts = key_points(kb)
    out = np.empty(len(pts) * 3, dtype=np.float32)
    pts.foreach_get("co", out)
    return out.reshape(-1, 3)


def set_vertex_groups(obj: bpy.types.Object, names, weights) -> None:
    """Create one vertex group per name and assign ``weights[i] = (vertex indices, weights)``.

    Influences are sorted by (group, weight) and added in one ``VertexGroup.add`` call per run of
    identical weights (many vertices have weight 1.0), the fastest bulk path bpy offers.
    """
    groups = [obj.vertex_groups.new(name=n) for n in names]
    for group, (verts, w) in zip(groups, weights):
        if verts.size == 0:
            continue
        w = np.asarray(w, dtype=np.float32)
        order = np.argsort(w, kind="stable")
        verts, w = np.asarray(verts)[order], w[order]
        cut = np.nonzero(np.diff(w))[0] + 1
        starts = np.concatenate([[0], cut])
        ends = np.concatenate([cut, [w.size]])
        vl = verts.tolist()
        wl = w.tolist()
        for s, e in zip(starts.tolist(), ends.tolist()):
            group.add(vl[s:e], wl[s], "REPLACE")


def evaluated_vertices(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph, world: bool = True) -> np.ndarray:
    """(V, 3) float64 vertex positions of the evaluated mesh (modifiers, shape keys, drivers), in
    world space (or object space with ``world=False``). Reads the evaluated object's mesh directly
    (no ``to_mesh`` copy)."""
    ev = obj.evaluated_get(depsgraph)
    me = ev.data
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    x = co.reshape(-1, 3).astype(np.float64)
    if world:
        m = np.array(ev.matrix_world, dtype=np.float64)
        x = x @ m[:3, :3].T + m[:3, 3]
    return x


def read_id_array(idb, name: str) -> np.ndarray | None:
    """An array custom property of a datablock (e.g. the Key's parameter mirror) as float64, or None."""
    cur = idb.get(name)
    if cur is None:
        return None
    try:
        return np.array(cur.to_list(), dtype=np.float64)
    except AttributeError:  # a scalar where an array belongs
        return None


def write_id_array(idb, name: str, values: np.ndarray) -> None:
    """Set an array custom property (doubles); the caller tags the datablock."""
    idb[name] = [float(x) for x in np.asarray(values, dtype=np.float64).reshape(-1)]
