"""Mesh utilities for the corrective pipeline (numpy + stdlib only).

Vertex adjacency (CSR), uniform Laplacian smoothing, vertex normals, multi-source mesh-graph
geodesics (Dijkstra on edge lengths), closed region volumes and a self-intersection proxy.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Adjacency",
    "adjacency",
    "geodesic_distance",
    "penetration",
    "region_volume",
    "smooth",
    "tangent_frames",
    "vertex_normals",
]


@dataclass
class Adjacency:
    """Undirected vertex graph in CSR form (neighbours of v = ``nbr[start[v]:start[v+1]]``)."""

    num_vertices: int
    start: np.ndarray  # (V+1,) int64
    nbr: np.ndarray  # (2E,) int64, sorted by source vertex
    src: np.ndarray  # (2E,) int64 source vertex of each directed edge
    degree: np.ndarray  # (V,) int64
    edges: np.ndarray  # (E, 2) unique undirected edges (a < b)
    first: np.ndarray  # (V,) a neighbour of every vertex (itself when isolated)


def adjacency(faces: np.ndarray, num_vertices: int) -> Adjacency:
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    e = np.unique(e, axis=0)
    d = np.concatenate([e, e[:, ::-1]])
    order = np.lexsort((d[:, 1], d[:, 0]))
    d = d[order]
    deg = np.bincount(d[:, 0], minlength=num_vertices).astype(np.int64)
    start = np.concatenate([[0], np.cumsum(deg)]).astype(np.int64)
    first = np.arange(num_vertices, dtype=np.int64)
    has = deg > 0
    first[has] = d[start[:-1][has], 1]
    return Adjacency(num_vertices, start, d[:, 1].copy(), d[:, 0].copy(), deg, e, first)


def smooth(x: np.ndarray, adj: Adjacency, iterations: int, step: float = 0.5) -> np.ndarray:
    """Uniform Laplacian smoothing ``x <- x + step (mean(neighbours) - x)``, ``iterations`` times.

    ``x`` is ``(V, 3)`` or ``(B, V, 3)`` (a batch of meshes with the same topology).
    """
    y = np.array(x, dtype=np.float64, copy=True)
    has = adj.degree > 0
    starts = adj.start[:-1][has]
    inv_deg = (1.0 / adj.degree[has])[:, None]
    batched = y.ndim == 3
    for _ in range(iterations):
        if batched:
            g = y[:, adj.nbr]  # (B, 2E, 3)
            mean = np.add.reduceat(g, starts, axis=1) * inv_deg[None]
            y[:, has] += step * (mean - y[:, has])
        else:
            mean = np.add.reduceat(y[adj.nbr], starts, axis=0) * inv_deg
            y[has] += step * (mean - y[has])
    return y


def vertex_normals(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals of ``(V, 3)`` or ``(B, V, 3)`` positions."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 3:
        return np.stack([vertex_normals(xi, faces) for xi in x])
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    fn = np.cross(b - a, c - a)
    V = x.shape[0]
    idx = f.reshape(-1)
    n = np.stack([np.bincount(idx, weights=np.repeat(fn[:, k], 3), minlength=V) for k in range(3)], axis=1)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    return n / np.maximum(norm, 1e-20)


def tangent_frames(x: np.ndarray, faces: np.ndarray, adj: Adjacency) -> np.ndarray:
    """Per-vertex orthonormal frames ``(..., V, 3, 3)`` (columns: tangent, bitangent, normal).

    The tangent is the direction to the vertex's first neighbour projected onto the tangent plane,
    so the frame is a deterministic function of the local surface (as in delta mush).
    """
    n = vertex_normals(x, faces)
    t = x[..., adj.first, :] - x
    t = t - n * np.sum(t * n, axis=-1, keepdims=True)
    t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-20)
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=-1)


def edge_lengths(x: np.ndarray, adj: Adjacency) -> np.ndarray:
    """Length of every directed edge (aligned with ``adj.nbr``)."""
    return np.linalg.norm(x[adj.nbr] - x[adj.src], axis=1)


def geodesic_distance(
    x: np.ndarray, adj: Adjacency, sources: np.ndarray, allowed: np.ndarray | None = None, limit: float = np.inf
) -> np.ndarray:
    """Multi-source Dijkstra on the edge graph (edge length = Euclidean length).

    Distances are 0 at ``sources``; vertices outside ``allowed`` (bool mask) are never entered;
    unreached vertices get ``inf``. Paths longer than ``limit`` are not expanded.
    """
    V = adj.num_vertices
    dist = np.full(V, np.inf)
    w = edge_lengths(np.asarray(x, dtype=np.float64), adj)
    start, nbr = adj.start, adj.nbr
    ok = np.ones(V, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    heap: list[tuple[float, int]] = []
    for s in np.asarray(sources, dtype=np.int64):
        if ok[s] and dist[s] > 0:
            dist[s] = 0.0
            heap.append((0.0, int(s)))
    heapq.heapify(heap)
    done = np.zeros(V, dtype=bool)
    while heap:
        d, v = heapq.heappop(heap)
        if done[v]:
            continue
        done[v] = True
        if d > limit:
            continue
        for k in range(start[v], start[v + 1]):
            u = int(nbr[k])
            if not ok[u] or done[u]:
                continue
            nd = d + w[k]
            if nd < dist[u]:
                dist[u] = nd
                heapq.heappush(heap, (nd, u))
    return dist


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Boundary edges ``(n, 2)`` (oriented as in their face) grouped into connected loops."""
    f = np.asarray(faces, dtype=np.int64)
    he = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(he, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = he[cnt[inv.reshape(-1)] == 1]
    if bnd.size == 0:
        return []
    verts = np.unique(bnd)
    parent = {int(v): int(v) for v in verts}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in bnd:
        ra, rb = find(int(a)), find(int(b))
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(int(a)) for a in bnd[:, 0]])
    return [bnd[roots == r] for r in np.unique(roots)]


def region_volume(x: np.ndarray, faces: np.ndarray, loops: list[np.ndarray] | None = None) -> float:
    """Volume enclosed by a (possibly open) triangle patch, each boundary loop closed by a fan.

    The fan apex of a loop is the loop's vertex centroid in ``x``; the result is the signed volume
    (divergence theorem) of the closed surface, so it is invariant to rigid motion of the patch.
    """
    f = np.asarray(faces, dtype=np.int64)
    if loops is None:
        loops = boundary_loops(f)
    x = np.asarray(x, dtype=np.float64)
    o = x[f].reshape(-1, 3).mean(axis=0)
    a, b, c = x[f[:, 0]] - o, x[f[:, 1]] - o, x[f[:, 2]] - o
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum()
    for loop in loops:
        apex = x[np.unique(loop)].mean(axis=0) - o
        # the cap runs against the boundary orientation
        p, q = x[loop[:, 1]] - o, x[loop[:, 0]] - o
        vol += np.einsum("ij,ij->i", p, np.cross(q, np.broadcast_to(apex, p.shape))).sum()
    return float(vol / 6.0)


class ClosedPatch:
    """Fast repeated :func:`region_volume` of one patch (local vertex arrays, vectorised caps)."""

    def __init__(self, faces: np.ndarray, loops: list[np.ndarray] | None = None):
        f = np.asarray(faces, dtype=np.int64)
        if loops is None:
            loops = boundary_loops(f)
        self.vertices = np.unique(f)
        self.faces = np.searchsorted(self.vertices, f)
        caps = list(loops)
        self.cap = np.searchsorted(self.vertices, np.concatenate(caps)) if caps else np.zeros((0, 2), np.int64)
        self.cap_loop = (
            np.concatenate([np.full(lp.shape[0], i) for i, lp in enumerate(caps)]) if caps else np.zeros(0, np.int64)
        )
        lv = [np.unique(lp) for lp in caps]
        self.loop_vertices = np.searchsorted(self.vertices, np.concatenate(lv)) if lv else np.zeros(0, np.int64)
        self.loop_of_vertex = (
            np.concatenate([np.full(v.size, i) for i, v in enumerate(lv)]) if lv else np.zeros(0, np.int64)
        )
        self.num_loops = len(caps)
        self.loop_counts = np.bincount(self.loop_of_vertex, minlength=self.num_loops).astype(np.float64)

    def volume_local(self, xl: np.ndarray) -> float:
        """Volume from the patch's own vertex positions ``xl`` (len(self.vertices), 3)."""
        o = xl.mean(axis=0)
        y = xl - o
        a, b, c = y[self.faces[:, 0]], y[self.faces[:, 1]], y[self.faces[:, 2]]
        vol = np.einsum("ij,ij->", a, _cross(b, c))
        if self.num_loops:
            apex = np.stack(
                [
                    np.bincount(self.loop_of_vertex, weights=y[self.loop_vertices, k], minlength=self.num_loops)
                    for k in range(3)
                ],
                axis=1,
            )
            apex /= self.loop_counts[:, None]
            p, q = y[self.cap[:, 1]], y[self.cap[:, 0]]
            vol += np.einsum("ij,ij->", p, _cross(q, apex[self.cap_loop]))
        return float(vol / 6.0)

    def volume(self, x: np.ndarray) -> float:
        return self.volume_local(np.asarray(x, dtype=np.float64)[self.vertices])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


def penetration(
    x: np.ndarray, normals: np.ndarray, query: np.ndarray, surface: np.ndarray, exclude: np.ndarray, radius: float
) -> tuple[int, float]:
    """Self-intersection proxy: vertices of ``query`` lying behind a nearby surface vertex.

    For every query vertex q the nearest vertex s of ``surface`` with ``exclude[q, s]`` False
    (pairs that are geodesically close in the rest pose are excluded: they are the same sheet of
    skin) is found; q penetrates when it lies within ``radius`` of s and on the inner side of s's
    normal, ``(x_q - x_s) · n_s < 0``. Returns (number of penetrating vertices, summed depth in m).
    """
    xq, xs = x[query], x[surface]
    d2 = ((xq[:, None, :] - xs[None, :, :]) ** 2).sum(-1)
    d2[exclude] = np.inf
    k = np.argmin(d2, axis=1)
    near = np.sqrt(d2[np.arange(query.size), k])
    side = np.einsum("ij,ij->i", xq - xs[k], normals[surface][k])
    pen = (near < radius) & (side < 0)
    return int(pen.sum()), float(-side[pen].sum())
