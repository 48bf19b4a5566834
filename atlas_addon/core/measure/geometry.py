"""Geometry of surface measurements: plane sections of a mesh and tape-measure girths (no bpy).

A *girth* is what a tailor's tape reads around a body part: the mesh is cut by a plane, the cut
points are projected into the plane and the tape runs around them, bridging hollows (the spine
groove, the cleavage, the gap between the thighs at hip level). That length is the perimeter of the
**convex hull** of the section, which also makes the value robust to small holes or open borders
in the cut (an armpit seam, a region boundary).

Everything here is vectorised numpy except the convex hull (monotone chain over at most a few
hundred points, ~0.1 ms).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "Section",
    "convex_hull",
    "edge_faces",
    "hull_contains",
    "hull_perimeter",
    "mesh_edges",
    "plane_basis",
    "plane_section",
    "polygon_edges",
    "polygon_perimeter",
    "section_components",
]


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges (n, 2) int64 of a triangle mesh, each row sorted."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def polygon_edges(sizes: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of a polygon mesh: (unique sorted edges (n, 2), and for every polygon side its edge
    pair and polygon id (s, 2), (s,)) — the input of :func:`edge_faces` for polygons. Measuring on
    the authored polygons (quads) instead of a triangulation keeps sections mirror-symmetric (a
    triangulation's diagonals usually are not)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    pid = np.repeat(np.arange(sizes.size), sizes)
    local = np.arange(corners.size) - np.repeat(start, sizes)
    nxt = np.repeat(start, sizes) + (local + 1) % np.repeat(sizes, sizes)
    sides = np.stack([corners, corners[nxt]], axis=1)
    sides.sort(axis=1)
    return np.unique(sides, axis=0), sides, pid


def edge_faces(faces: np.ndarray, edges: np.ndarray, sides=None) -> np.ndarray:
    """(n, 2) the faces on either side of each edge of ``edges`` (sorted rows, as from
    :func:`mesh_edges`); -1 where an edge has only one face (a border). Non-manifold edges keep two.
    ``sides`` = (side edges (s, 2) sorted, polygon ids (s,)) from :func:`polygon_edges` for polygon
    meshes (then ``faces`` is ignored)."""
    if sides is None:
        f = np.asarray(faces, dtype=np.int64)
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        e.sort(axis=1)
        fid = np.tile(np.arange(f.shape[0]), 3)
    else:
        e, fid = np.asarray(sides[0], dtype=np.int64), np.asarray(sides[1], dtype=np.int64)
    V = int(max(e.max(initial=0), edges.max(initial=0))) + 1
    key = e[:, 0] * V + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, fid = key[order], fid[order]
    want = edges[:, 0] * V + edges[:, 1]
    lo = np.searchsorted(key, want, side="left")
    hi = np.searchsorted(key, want, side="right")
    out = -np.ones((edges.shape[0], 2), dtype=np.int64)
    has = hi > lo
    out[has, 0] = fid[lo[has]]
    two = hi - lo >= 2
    out[two, 1] = fid[lo[two] + 1]
    return out


def section_components(crossed: np.ndarray, faces_of_edge: np.ndarray) -> np.ndarray:
    """Connected components (labels (m,), the smallest member index) of the cut points of a
    section: two cut points are connected when their edges share a face (a triangle crossing the
    plane has two cut edges). ``crossed`` are indices into ``faces_of_edge`` (n, 2) of the crossed
    edges. Vectorised union-find (hooking + pointer jumping, O(log m) rounds)."""
    m = crossed.size
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    fid = faces_of_edge[crossed].reshape(-1)
    pid = np.repeat(np.arange(m), 2)
    ok = fid >= 0
    fid, pid = fid[ok], pid[ok]
    order = np.argsort(fid, kind="stable")
    fid, pid = fid[order], pid[order]
    same = np.nonzero(fid[1:] == fid[:-1])[0]
    u, v = pid[same], pid[same + 1]
    parent = np.arange(m)
    for _ in range(64):
        pu, pv = parent[u], parent[v]
        hi, lo = np.maximum(pu, pv), np.minimum(pu, pv)
        changed = hi != lo
        if not changed.any():
            break
        np.minimum.at(parent, hi[changed], lo[changed])
        while True:  # pointer jumping to the roots
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt
    return parent


def hull_contains(points2d: np.ndarray, q: np.ndarray) -> bool:
    """True if 2-D point ``q`` lies inside the convex hull of ``points2d``: seen from q, the points
    leave no angular gap of half a turn or more (no hull needed)."""
    d = np.asarray(points2d, dtype=np.float64) - q
    if d.shape[0] < 3:
        return False
    ang = np.sort(np.arctan2(d[:, 1], d[:, 0]))
    gaps = np.diff(np.concatenate([ang, ang[:1] + 2.0 * np.pi]))
    return bool(gaps.max() < np.pi)


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal in-plane axes (u, v) of a plane with unit ``normal``; deterministic."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = ref - (ref @ n) * n
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(n, u)])


class Section:
    """Points where the edges of a mesh cross a plane ``n · x = c``.

    ``edges`` (m, 2) are the crossing edges, ``index`` (m,) their rows in the edge array that was
    cut, ``t`` (m,) the position along each (0 at the first vertex), ``points`` (m, 3) the
    crossing points.
    """

    __slots__ = ("edges", "index", "points", "t")

    def __init__(self, edges: np.ndarray, t: np.ndarray, points: np.ndarray, index: np.ndarray):
        self.edges = edges
        self.t = t
        self.points = points
        self.index = index

    def __len__(self) -> int:
        return int(self.t.size)


def plane_section(vertices: np.ndarray, edges: np.ndarray, normal: np.ndarray, offset: float) -> Section:
    """Cut the edges ``edges`` of a mesh with vertices ``vertices`` by the plane ``normal · x = offset``.

    An edge crosses when its two ends lie strictly on opposite sides (an end exactly on the plane
    counts as the positive side, so a vertex on the plane is reported once per crossing edge pair,
    never twice for the same edge).
    """
    x = np.asarray(vertices, dtype=np.float64)
    nrm = np.asarray(normal, dtype=np.float64)
    xa, xb = x[edges[:, 0]], x[edges[:, 1]]
    da, db = xa @ nrm - offset, xb @ nrm - offset
    cross = (da < 0.0) != (db < 0.0)
    da, db = da[cross], db[cross]
    t = da / (da - db)
    xa = xa[cross]
    pts = xa + t[:, None] * (xb[cross] - xa)
    return Section(edges[cross], t, pts, np.nonzero(cross)[0])


def convex_hull(points2d: np.ndarray) -> np.ndarray:
    """Indices of the convex hull of 2-D points, counter-clockwise, no repeated first point
    (Andrew's monotone chain; collinear points on the hull are dropped)."""
    p = np.asarray(points2d, dtype=np.float64)
    n = p.shape[0]
    if n < 3:
        return np.arange(n)
    order = np.lexsort((p[:, 1], p[:, 0]))
    xs = p[order, 0].tolist()
    ys = p[order, 1].tolist()

    def chain(idx):
        out: list[int] = []
        for i in idx:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (xs[b] - xs[a]) * (ys[i] - ys[a]) - (ys[b] - ys[a]) * (xs[i] - xs[a]) > 0.0:
                    break
                out.pop()
            out.append(i)
        return out

    lower = chain(range(n))
    upper = chain(range(n - 1, -1, -1))
    hull = lower[:-1] + upper[:-1]
    return order[np.array(hull, dtype=np.int64)]


def polygon_perimeter(points: np.ndarray) -> float:
    """Perimeter of a closed polygon given by its corners in order (any dimension)."""
    p = np.asarray(points, dtype=np.float64)
    if p.shape[0] < 2:
        return 0.0
    return float(np.linalg.norm(p - np.roll(p, -1, axis=0), axis=1).sum())


def hull_perimeter(points2d: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(perimeter, hull indices, d perimeter / d hull point (h, 2)) of the convex hull of 2-D points.

    The gradient holds for the hull corners (the other points do not touch the tape): each corner
    pulls along the unit vectors to its two neighbours.
    """
    p = np.asarray(points2d, dtype=np.float64)
    idx = convex_hull(p)
    if idx.size < 2:
        return 0.0, idx, np.zeros((idx.size, 2))
    h = p[idx]
    d_next = h - np.roll(h, -1, axis=0)  # corner k minus corner k+1
    seg = np.linalg.norm(d_next, axis=1)
    u = d_next / np.maximum(seg, 1e-15)[:, None]
    grad = u - np.roll(u, 1, axis=0)  # d|h_k - h_{k+1}|/dh_k + d|h_{k-1} - h_k|/dh_k
    return float(seg.sum()), idx, grad
