"""Levels of detail as plain data: everything a LOD body mesh needs, mapped from the full model (no bpy).

A model's ``lod_<name>`` block (format §4.12) gives a triangle mesh whose every vertex is a
barycentric combination of three full-resolution vertices, ``v_lod = Σ w · v[idx]``. Because that
map is linear, everything that is linear in the vertices maps *exactly*: the template, every
surface-shape and expression shape key, the pose-corrective offsets. Skinning is mapped by
blending the three vertices' skin weights (the LBS of blended weights differs from the blend of
LBS results only to second order; measured on the default body in tests/unit/test_lod.py). UVs
come from the full mesh's UV islands so texture seams stay seams (:func:`lod_uvs`).

:func:`lod_mesh` returns a :class:`LodMesh` for a LOD name (``""`` = the full mesh itself, so one
code path builds both); results are cached per model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import caches
from .rigplan import mesh_topology, vertex_group_weights

__all__ = ["FULL", "LodMesh", "lod_mesh", "lod_uvs", "map_offsets", "normalize_name"]

FULL = ""
MAX_INFLUENCES = 8


def normalize_name(model, name: str | None) -> str:
    """ "" for the full mesh (None, "", "full"), else a LOD name of the model; ValueError otherwise."""
    if name is None or name == "" or name.lower() == "full":
        return FULL
    if name not in model.lod_names:
        raise ValueError(
            f"model '{model.name}' has no level of detail {name!r} (levels: {', '.join(model.lod_names) or 'none'})"
        )
    return name


@dataclass
class LodMesh:
    """A body mesh of one level of detail.

    ``index``/``weights`` (n, 3) map full vertices onto it (None for the full mesh); ``sizes`` /
    ``corners`` are its polygons, ``uvs`` (C, 2) per-corner UVs or None; ``skin`` per joint the
    (vertex indices, weights) of its vertex groups.
    """

    name: str
    num_vertices: int
    template: np.ndarray  # (n, 3) float32
    sizes: np.ndarray
    corners: np.ndarray
    uvs: np.ndarray | None
    index: np.ndarray | None
    weights: np.ndarray | None
    skin: list[tuple[np.ndarray, np.ndarray]]

    def map(self, x: np.ndarray) -> np.ndarray:
        """Full-resolution per-vertex data (V, k) -> this mesh's vertices (n, k)."""
        if self.index is None or self.weights is None:
            return np.asarray(x)
        return map_offsets(self.index, self.weights, x)


def map_offsets(index: np.ndarray, weights: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Σ w · x[idx] per LOD vertex (x: (V, k), any float dtype; float32 out for float32 in)."""
    x = np.asarray(x)
    w = weights.astype(x.dtype if x.dtype.kind == "f" else np.float64)
    return np.einsum("nk,nkc->nc", w, x[index])


def _skin(model, index: np.ndarray | None, weights: np.ndarray | None) -> list[tuple[np.ndarray, np.ndarray]]:
    if index is None or weights is None:
        return vertex_group_weights(model)
    n = index.shape[0]
    J = model.num_joints
    dense = np.zeros((n, J))
    for k in range(3):  # blend the three source vertices' weights
        src = index[:, k]
        w = weights[:, k].astype(np.float64)
        rows = np.repeat(np.arange(n), model.skin_indices.shape[1])
        np.add.at(
            dense,
            (rows, model.skin_indices[src].reshape(-1)),
            (model.skin_weights[src].astype(np.float64) * w[:, None]).reshape(-1),
        )
    # at most MAX_INFLUENCES per vertex, renormalised (game engines and exporters expect a cap)
    if (dense > 0).sum(axis=1).max(initial=0) > MAX_INFLUENCES:
        cut = np.sort(dense, axis=1)[:, -MAX_INFLUENCES][:, None]
        dense = np.where(dense >= cut, dense, 0.0)
    dense /= np.maximum(dense.sum(axis=1, keepdims=True), 1e-12)
    out = []
    for j in range(J):
        v = np.nonzero(dense[:, j] > 0)[0]
        out.append((v, dense[v, j].astype(np.float32)))
    return out


def lod_uvs(model, faces: np.ndarray, index: np.ndarray, weights: np.ndarray) -> np.ndarray | None:
    """Per-corner UVs (3 F, 2) of a LOD triangle mesh, or None without model UVs.

    A corner's candidate UVs come from every full-mesh polygon that contains all of its
    (non-zero weight) source vertices, interpolated with the barycentric weights in that polygon's
    own corner UVs: one candidate inside a polygon, several on a polygon edge or at a vertex (where
    UV seams are). Each triangle takes the combination with the shortest UV perimeter, so it stays
    in one UV island whenever the full mesh allows (always for a vertex-subset LOD such as
    ``notoes``). A decimated triangle whose corners lie inside polygons of different islands has
    no seam-free choice and keeps its corners' own UVs (the decimation did not respect seams).
    """
    if model.polygons is None or model.polygon_uvs is None:
        return None
    sizes, corners = model.polygons
    uvs = np.asarray(model.polygon_uvs, dtype=np.float64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    polys_of: dict[int, list[int]] = {}
    for p, (s0, n) in enumerate(zip(starts.tolist(), sizes.tolist())):
        for v in corners[s0 : s0 + n].tolist():
            polys_of.setdefault(v, []).append(p)
    corner_uv: dict[tuple[int, int], np.ndarray] = {}

    def uv_in(p: int, v: int) -> np.ndarray:
        hit = corner_uv.get((p, v))
        if hit is None:
            s0, n = int(starts[p]), int(sizes[p])
            k = corners[s0 : s0 + n].tolist().index(v)
            hit = uvs[s0 + k]
            corner_uv[(p, v)] = hit
        return hit

    if np.all(weights.max(axis=1) > 1.0 - 1e-7):  # a vertex subset: each triangle lies in a polygon
        src = index[np.arange(index.shape[0]), np.argmax(weights, axis=1)]
        out = np.zeros((faces.shape[0] * 3, 2))
        unresolved = []
        for t, tri in enumerate(src[faces].tolist()):
            common = set(polys_of.get(tri[0], ())) & set(polys_of.get(tri[1], ())) & set(polys_of.get(tri[2], ()))
            if common:
                p = min(common)
                out[3 * t : 3 * t + 3] = [uv_in(p, v) for v in tri]
            else:
                unresolved.append(t)
        if not unresolved:
            return out.astype(np.float32)
        faces_left = faces[unresolved]
        rest = lod_uvs_by_candidates(faces_left, index, weights, polys_of, uv_in)
        for k, t in enumerate(unresolved):
            out[3 * t : 3 * t + 3] = rest[3 * k : 3 * k + 3]
        return out.astype(np.float32)
    return lod_uvs_by_candidates(faces, index, weights, polys_of, uv_in).astype(np.float32)


def lod_uvs_by_candidates(faces, index, weights, polys_of, uv_in) -> np.ndarray:
    """Per-corner UVs choosing, per triangle, the shortest-perimeter combination of candidates."""
    cands: list[list[np.ndarray]] = []
    for srcs, ws in zip(index.tolist(), weights.astype(np.float64).tolist()):
        use = [(s, w) for s, w in zip(srcs, ws) if w > 1e-7] or [(srcs[0], 1.0)]
        common = set(polys_of.get(use[0][0], ()))
        for s, _w in use[1:]:
            common &= set(polys_of.get(s, ()))
        tot = sum(w for _, w in use)
        c = [sum(w * uv_in(p, s) for s, w in use) / tot for p in sorted(common)]
        cands.append(c or [np.zeros(2)])
    out = np.zeros((faces.shape[0] * 3, 2))
    for t, tri in enumerate(faces.tolist()):
        options = [cands[v] for v in tri]
        best = [o[0] for o in options]
        if not all(len(o) == 1 for o in options):
            best_len = float("inf")
            for a in options[0]:
                for b in options[1]:
                    for c in options[2]:
                        ln = float(np.linalg.norm(a - b) + np.linalg.norm(b - c) + np.linalg.norm(c - a))
                        if ln < best_len:
                            best, best_len = [a, b, c], ln
        out[3 * t : 3 * t + 3] = best
    return out


_CACHE = caches.model_cache("lod_meshes", "LodMesh (mapped template, skin, UVs) per model and LOD name")


def lod_mesh(model, name: str | None) -> LodMesh:
    """The :class:`LodMesh` of ``name`` ("" / None / "full" = the full mesh). Cached per model."""
    name = normalize_name(model, name)
    per_model = _CACHE.setdefault(model, {})
    hit = per_model.get(name)
    if hit is not None:
        return hit
    if name == FULL:
        sizes, corners, uvs = mesh_topology(model)
        mesh = LodMesh(
            FULL, model.num_vertices, model.template.copy(), sizes, corners, uvs, None, None, _skin(model, None, None)
        )
    else:
        faces, idx, w = model.lod(name)
        idx = np.asarray(idx, dtype=np.int64)
        w = np.asarray(w, dtype=np.float64)
        w = w / w.sum(axis=1, keepdims=True)
        faces = np.asarray(faces, dtype=np.int64)
        template = map_offsets(idx, w, model.template.astype(np.float64)).astype(np.float32)
        mesh = LodMesh(
            name,
            int(idx.shape[0]),
            template,
            np.full(faces.shape[0], 3, dtype=np.int32),
            faces.reshape(-1).astype(np.int32),
            lod_uvs(model, faces, idx, w),
            idx,
            w,
            _skin(model, idx, w),
        )
    per_model[name] = mesh
    return mesh
