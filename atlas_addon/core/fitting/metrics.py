"""Fit quality figures: Procrustes-aligned joint and vertex errors (as in the ATLAS paper's Table 3)."""

from __future__ import annotations

import numpy as np

__all__ = ["pa_error_mm", "procrustes"]


def procrustes(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``source`` (N, 3) aligned to ``target`` by the best similarity (rotation, translation, scale)."""
    a = np.asarray(source, dtype=np.float64)
    b = np.asarray(target, dtype=np.float64)
    ma, mb = a.mean(0), b.mean(0)
    a0, b0 = a - ma, b - mb
    u, s, vt = np.linalg.svd(a0.T @ b0)
    d = np.sign(np.linalg.det(u @ vt))
    dm = np.diag([1.0, 1.0, d])
    r = u @ dm @ vt  # a0 @ r ≈ b0
    scale = float((s * np.diag(dm)).sum() / max((a0 * a0).sum(), 1e-18))
    return scale * a0 @ r + mb


def pa_error_mm(pred: np.ndarray, gt: np.ndarray) -> float:
    """Mean Euclidean error (mm) after Procrustes alignment with scale."""
    al = procrustes(pred, gt)
    return float(np.linalg.norm(al - np.asarray(gt, dtype=np.float64), axis=1).mean() * 1000.0)
