"""Reading photos and masks, writing PNGs (OpenImageIO when importable, else Blender's image loader).

Every read checks the file and the image header (size, channels) before pixels are decoded, and
raises the typed :mod:`~atlas_addon.core.errors` fit errors with the problem named.
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

from ..bridge import fit_io
from ..core.errors import FitImageError, FitMaskError

__all__ = ["MAX_SIDE", "image_size", "read_image", "read_mask", "write_png"]

MAX_SIDE = 16384
MAX_BYTES = 512 * 1024 * 1024

try:  # bundled with Blender 4+ and pinned in the dev venv; optional
    import OpenImageIO as _oiio  # noqa: N813 - the module name, aliased private
except ImportError:  # pragma: no cover - depends on the Blender build
    _oiio = None


def _check_file(path: Path, error) -> None:
    if not str(path):
        raise error("no file given")
    if not path.is_file():
        raise error(f"file not found: {path}")
    if path.stat().st_size > MAX_BYTES:
        raise error(f"file is too large ({path.stat().st_size // 2**20} MB): {path}")


def _read(path: str | os.PathLike, error, what: str) -> np.ndarray:
    """(H, W, C) float32 in [0, 1] (floats as stored for HDR/EXR), top row first."""
    p = Path(bpy.path.abspath(str(path)))
    _check_file(p, error)
    if _oiio is not None:
        inp = _oiio.ImageInput.open(str(p))
        if inp is None:
            raise error(f"cannot read the {what} {p.name}: {_oiio.geterror() or 'unknown format'}")
        try:
            s = inp.spec()
            if s.width <= 0 or s.height <= 0 or max(s.width, s.height) > MAX_SIDE:
                raise error(f"the {what} {p.name} has an unusable size {s.width}×{s.height}")
            px = inp.read_image(0, 0, 0, s.nchannels, "float")
        finally:
            inp.close()
        if px is None:
            raise error(f"cannot decode the {what} {p.name}")
        px = np.asarray(px, dtype=np.float32)
        return px.reshape(s.height, s.width, s.nchannels)
    try:
        img = bpy.data.images.load(str(p), check_existing=False)
    except RuntimeError as exc:
        raise error(f"cannot read the {what} {p.name}: {exc}") from None
    try:
        w, h = img.size
        if w <= 0 or h <= 0 or max(w, h) > MAX_SIDE:
            raise error(f"the {what} {p.name} has an unusable size {w}×{h}")
        return fit_io.image_pixels(img)
    finally:
        bpy.data.images.remove(img)


def read_image(path) -> np.ndarray:
    """The photo as (H, W, 3) float32 RGB (grey images are repeated to three channels)."""
    px = _read(path, FitImageError, "image")
    if px.shape[2] == 1:
        px = np.repeat(px, 3, axis=2)
    px = px[:, :, :3]
    if not np.isfinite(px).all():
        px = np.nan_to_num(px, nan=0.0, posinf=1.0, neginf=0.0)
    return px


def image_size(path) -> tuple[int, int]:
    """(width, height) of an image file, from its header when possible."""
    p = Path(bpy.path.abspath(str(path)))
    _check_file(p, FitImageError)
    if _oiio is not None:
        inp = _oiio.ImageInput.open(str(p))
        if inp is None:
            raise FitImageError(f"cannot read the image {p.name}: {_oiio.geterror() or 'unknown format'}")
        s = inp.spec()
        inp.close()
        return int(s.width), int(s.height)
    h, w = read_image(p).shape[:2]
    return w, h


def read_mask(path, size: tuple[int, int] | None = None) -> np.ndarray:
    """A person mask as (H, W) bool: non-zero = person (the alpha channel if the other channels are
    constant, else any colour channel). ``size`` (W, H) must match when given."""
    px = _read(path, FitMaskError, "mask")
    h, w = px.shape[:2]
    if size is not None and (w, h) != tuple(size):
        raise FitMaskError(f"the mask is {w}×{h} px but the image is {size[0]}×{size[1]} px")
    px = np.nan_to_num(px)
    if px.shape[2] in (2, 4) and np.ptp(px[:, :, : px.shape[2] - 1]) == 0:
        m = px[:, :, -1] > 0
    else:
        m = (px[:, :, : min(3, px.shape[2])] > 0).any(axis=2)
    if not m.any():
        raise FitMaskError("the mask is empty (no non-zero pixel)")
    return m


def write_png(path, rgb: np.ndarray) -> None:
    """Write (H, W, 3|4) float pixels in [0, 1] as an 8-bit PNG."""
    a = np.clip(np.asarray(rgb, dtype=np.float32), 0.0, 1.0)
    if a.shape[2] == 3:
        a = np.concatenate([a, np.ones((*a.shape[:2], 1), dtype=np.float32)], axis=2)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if _oiio is not None:
        out = _oiio.ImageOutput.create(str(path))
        spec = _oiio.ImageSpec(a.shape[1], a.shape[0], 4, "uint8")
        out.open(str(path), spec)
        out.write_image((a * 255.0 + 0.5).astype(np.uint8))
        out.close()
        return
    img = fit_io.new_image("ATLAS_fit_png", a)
    try:
        img.filepath_raw = str(path)
        img.file_format = "PNG"
        img.save()
    finally:
        bpy.data.images.remove(img)
