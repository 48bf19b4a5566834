"""Silhouette geometry in numpy: mask outlines with normals, rendered outlines with surface points,
nearest-point queries, IoU.

Pixel (column i, row j) covers ``[i, i+1) × [j, j+1)``; its centre is ``(i + ½, j + ½)`` in the
projection's continuous pixel coordinates (:mod:`.camera`). An *outline pair* is two 4-neighbour
pixels A (inside) and B (outside); the silhouette crosses their centre-to-centre segment at its
midpoint (the micro-edges of Rasterized Edge Gradients). Pairs at the image border do not exist, so
a body cut by the frame has no outline there (correct: the frame is not a body edge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Outline",
    "SurfaceOutline",
    "blur",
    "iou",
    "mask_outline",
    "nearest",
    "surface_outline",
]


@dataclass
class Outline:
    """Outline of a binary mask: points (N, 2) at micro-edge midpoints, outward unit normals (N, 2),
    and the inside pixel (N, 2) int (column, row) of each pair."""

    points: np.ndarray
    normals: np.ndarray
    inside: np.ndarray

    def subsample(self, max_points: int) -> Outline:
        n = self.points.shape[0]
        if n <= max_points:
            return self
        idx = np.linspace(0, n - 1, max_points).round().astype(np.int64)
        return Outline(self.points[idx], self.normals[idx], self.inside[idx])


def blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur (edge-clamped) of a 2D float array."""
    r = max(1, int(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    a = np.pad(np.asarray(img, dtype=np.float64), r, mode="edge")
    a = sum(k[i] * a[:, i : i + a.shape[1] - 2 * r] for i in range(2 * r + 1))
    a = sum(k[i] * a[i : i + a.shape[0] - 2 * r, :] for i in range(2 * r + 1))
    return a


def _pairs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(inside pixels (N, 2) as (col, row), unit direction inside->outside (N, 2))."""
    m = np.asarray(mask, dtype=bool)
    out_a, out_d = [], []
    # horizontal neighbours (col, col+1)
    h = m[:, :-1] != m[:, 1:]
    r, c = np.nonzero(h)
    left_in = m[r, c]
    out_a.append(np.stack([np.where(left_in, c, c + 1), r], axis=1))
    out_d.append(np.stack([np.where(left_in, 1.0, -1.0), np.zeros(r.size)], axis=1))
    v = m[:-1, :] != m[1:, :]
    r, c = np.nonzero(v)
    top_in = m[r, c]
    out_a.append(np.stack([c, np.where(top_in, r, r + 1)], axis=1))
    out_d.append(np.stack([np.zeros(r.size), np.where(top_in, 1.0, -1.0)], axis=1))
    return np.concatenate(out_a).astype(np.int64), np.concatenate(out_d)


def mask_outline(mask: np.ndarray, normal_sigma: float = 2.0) -> Outline:
    """Outline of a binary mask with smooth outward normals (gradient of the blurred mask)."""
    m = np.asarray(mask, dtype=bool)
    inside, d = _pairs(m)
    pts = inside + 0.5 + 0.5 * d
    if not inside.size:
        return Outline(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2), dtype=np.int64))
    b = blur(m.astype(np.float64), normal_sigma)
    gy, gx = np.gradient(b)
    # sample the gradient at the two pixels of each pair (average), outward = −gradient
    ox = inside + d.astype(np.int64)
    g = -0.5 * (
        np.stack([gx[inside[:, 1], inside[:, 0]], gy[inside[:, 1], inside[:, 0]]], axis=1)
        + np.stack([gx[ox[:, 1], ox[:, 0]], gy[ox[:, 1], ox[:, 0]]], axis=1)
    )
    n = np.linalg.norm(g, axis=1, keepdims=True)
    normals = np.where(n > 1e-9, g / np.maximum(n, 1e-12), d)
    return Outline(pts, normals, inside)


@dataclass
class SurfaceOutline:
    """Rendered outline: per pair the triangle (N,), barycentrics (N, 3) of the surface point seen at
    the inside pixel, and the screen offset (N, 2) from that point's projection to the micro-edge."""

    faces: np.ndarray
    barycentrics: np.ndarray
    offsets: np.ndarray
    points: np.ndarray  # (N, 2) micro-edge midpoints


def surface_outline(face_ids: np.ndarray, faces: np.ndarray, uv: np.ndarray, max_points: int = 4000) -> SurfaceOutline:
    """Outline pairs of a rendered id image (−1 = background) as surface points.

    ``faces`` (F, 3) triangles and ``uv`` (V, 2) the projected vertices of the rendered mesh. The
    surface point of a pair is the inside pixel centre in its triangle (screen-space barycentrics,
    clipped into the triangle); the offset carries it to the micro-edge.
    """
    ids = np.asarray(face_ids)
    inside, d = _pairs(ids >= 0)
    if inside.shape[0] > max_points:
        idx = np.linspace(0, inside.shape[0] - 1, max_points).round().astype(np.int64)
        inside, d = inside[idx], d[idx]
    f = ids[inside[:, 1], inside[:, 0]].astype(np.int64)
    c = inside + 0.5
    tri = uv[faces[f]]  # (N, 3, 2)
    a, b, cc = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, cc - a, c - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    ok = np.abs(den) > 1e-12
    den = np.where(ok, den, 1.0)
    l1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    l2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    bary = np.stack([1 - l1 - l2, l1, l2], axis=1)
    bary = np.where(ok[:, None], bary, 1.0 / 3.0)
    bary = np.clip(bary, 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    proj = np.einsum("nk,nkc->nc", bary, tri)
    mid = c + 0.5 * d
    return SurfaceOutline(f, bary, mid - proj, mid)


def nearest(query: np.ndarray, ref: np.ndarray, chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """Index (Q,) of the nearest ref point and the distance (Q,), brute force in chunks."""
    q = np.asarray(query, dtype=np.float64)
    r = np.asarray(ref, dtype=np.float64)
    idx = np.zeros(q.shape[0], dtype=np.int64)
    dist = np.full(q.shape[0], np.inf)
    if not r.size or not q.size:
        return idx, dist
    rr = (r * r).sum(axis=1)
    for s in range(0, q.shape[0], chunk):
        qq = q[s : s + chunk]
        d2 = (qq * qq).sum(axis=1)[:, None] + rr[None, :] - 2.0 * qq @ r.T
        i = np.argmin(d2, axis=1)
        idx[s : s + chunk] = i
        dist[s : s + chunk] = np.sqrt(np.maximum(d2[np.arange(i.size), i], 0.0))
    return idx, dist


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
