"""The fit overlay (numpy only): the photo with the fitted silhouette outline, the target keypoints
(red dots) and the fitted keypoints (cyan rings) joined by short yellow lines."""

from __future__ import annotations

import numpy as np

__all__ = ["draw_overlay"]


def _disc(img, x, y, r, color, ring=False):
    h, w = img.shape[:2]
    x0, x1 = max(int(x - r - 1), 0), min(int(x + r + 2), w)
    y0, y1 = max(int(y - r - 1), 0), min(int(y + r + 2), h)
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    d = np.hypot(xx + 0.5 - x, yy + 0.5 - y)
    sel = (np.abs(d - r) < 0.8) if ring else (d <= r)
    img[y0:y1, x0:x1][sel] = color


def _line(img, a, b, color):
    n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1]), 1)) + 1
    t = np.linspace(0.0, 1.0, n)
    x = (a[0] + t * (b[0] - a[0])).astype(int)
    y = (a[1] + t * (b[1] - a[1])).astype(int)
    ok = (x >= 0) & (x < img.shape[1]) & (y >= 0) & (y < img.shape[0])
    img[y[ok], x[ok]] = color


def draw_overlay(
    photo: np.ndarray,
    fitted_mask: np.ndarray | None,
    target_xy: np.ndarray,
    target_visible: np.ndarray,
    fitted_xy: np.ndarray,
    target_mask: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W, 3) float image in [0, 1]."""
    img = np.clip(np.asarray(photo, dtype=np.float32)[:, :, :3], 0.0, 1.0).copy()
    h, w = img.shape[:2]
    scale = max(h, w) / 512.0
    r = max(2.0, 2.5 * scale)
    if target_mask is not None:  # the target outline, thin and dark blue
        m = np.asarray(target_mask, dtype=bool)
        edge = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
        img[edge] = 0.5 * img[edge] + 0.5 * np.array([0.1, 0.2, 1.0])
    if fitted_mask is not None:
        m = np.asarray(fitted_mask, dtype=bool)
        edge = m & ~(np.roll(m, 1, 0) & np.roll(m, -1, 0) & np.roll(m, 1, 1) & np.roll(m, -1, 1))
        thick = max(1, round(scale))
        for _ in range(thick - 1):
            edge = edge | np.roll(edge, 1, 0) | np.roll(edge, 1, 1)
        img[edge] = np.array([0.1, 1.0, 0.2])
    vis = np.asarray(target_visible, dtype=bool) & np.isfinite(fitted_xy).all(axis=1)
    for i in np.nonzero(vis)[0]:
        _line(img, target_xy[i], fitted_xy[i], np.array([1.0, 0.9, 0.1]))
    for i in np.nonzero(vis)[0]:
        _disc(img, target_xy[i, 0], target_xy[i, 1], r, np.array([1.0, 0.15, 0.1]))
        _disc(img, fitted_xy[i, 0], fitted_xy[i, 1], r + 1.5, np.array([0.1, 0.95, 1.0]), ring=True)
    return img
