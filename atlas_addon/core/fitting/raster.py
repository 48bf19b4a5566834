"""Box downscaling of images read in bands of rows (bpy-free).

The fit works on the photo at a working size (:func:`.camera.working_size`); a 12 MP phone photo or a small PNG
that declares 10000×10000 px must get there without ever holding the full-resolution image as floats (the latter
took 11 GB). :class:`BoxDownscaler` takes rows as they are decoded and sums every source pixel into exactly one
working pixel (the bin its position falls in), so peak memory is one band plus the working image.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BoxDownscaler", "box_downscale"]


def _bin_of(n_src: int, n_dst: int) -> np.ndarray:
    """Working index of every source index (monotonic; every working index gets at least one source index)."""
    return (np.arange(n_src, dtype=np.int64) * n_dst) // n_src


class BoxDownscaler:
    """Accumulates (rows, W, C) bands of a ``src`` (W, H) image into the mean over each pixel's box at ``dst``."""

    def __init__(self, src: tuple[int, int], dst: tuple[int, int], channels: int):
        (self.W, self.H), (self.w, self.h) = (int(src[0]), int(src[1])), (int(dst[0]), int(dst[1]))
        if not (1 <= self.w <= self.W and 1 <= self.h <= self.H):
            raise ValueError(f"cannot box-downscale {self.W}×{self.H} to {self.w}×{self.h}")
        self.channels = int(channels)
        self._col = _bin_of(self.W, self.w)
        self._row = _bin_of(self.H, self.h)
        self._col_starts = np.flatnonzero(np.r_[True, self._col[1:] != self._col[:-1]])
        self._sum = np.zeros((self.h, self.w, self.channels), dtype=np.float64)
        self._rows_done = 0

    def band_rows(self, max_floats: int = 1 << 24) -> int:
        """How many source rows to decode at a time for about ``max_floats`` floats per band."""
        return max(1, min(self.H, max_floats // max(1, self.W * self.channels)))

    def add(self, y0: int, band: np.ndarray) -> None:
        """Source rows ``y0 ..`` as (rows, W, C) (bands in order, each row once)."""
        band = np.asarray(band, dtype=np.float64).reshape(-1, self.W, self.channels)
        if y0 != self._rows_done:
            raise ValueError(f"rows must come in order: expected row {self._rows_done}, got {y0}")
        cols = np.add.reduceat(band, self._col_starts, axis=1)  # (rows, w, C)
        dst_rows = self._row[y0 : y0 + band.shape[0]]
        starts = np.flatnonzero(np.r_[True, dst_rows[1:] != dst_rows[:-1]])
        self._sum[dst_rows[starts]] += np.add.reduceat(cols, starts, axis=0)
        self._rows_done += band.shape[0]

    def result(self) -> np.ndarray:
        """(h, w, C) float32 means."""
        if self._rows_done != self.H:
            raise ValueError(f"{self._rows_done} of {self.H} rows were added")
        nx = np.bincount(self._col, minlength=self.w).astype(np.float64)
        ny = np.bincount(self._row, minlength=self.h).astype(np.float64)
        return (self._sum / (ny[:, None, None] * nx[None, :, None])).astype(np.float32)


def box_downscale(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(H, W, C) -> (h, w, C) box means at ``size`` (w, h); the image itself when the size is its own."""
    img = np.asarray(img)
    H, W = img.shape[:2]
    if tuple(size) == (W, H):
        return img.astype(np.float32, copy=False)
    d = BoxDownscaler((W, H), size, img.shape[2] if img.ndim == 3 else 1)
    d.add(0, img.reshape(H, W, -1))
    return d.result()
