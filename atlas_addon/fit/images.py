"""Reading photos and masks, writing PNGs (OpenImageIO when importable, else Blender's image loader).

Every read checks the file and the image header (size, channels) before pixels are decoded, and
raises the typed :mod:`~atlas_addon.core.errors` fit errors with the problem named.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..bridge import fit_io
from ..core.errors import FitImageError, FitMaskError
from ..core.fitting.raster import BoxDownscaler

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


def _bands(path, error, what: str):
    """((W, H), channels, iterator of (y0, (rows, W, C) float32 band)) of an image file, top row first: the header
    is checked before any pixel is decoded, and pixels are decoded a band of rows at a time (never the whole image
    as floats, see :mod:`~atlas_addon.core.fitting.raster`)."""
    p = Path(bpy.path.abspath(str(path)))
    _check_file(p, error)
    if _oiio is not None:
        inp = _oiio.ImageInput.open(str(p))
        if inp is None:
            raise error(f"cannot read the {what} {p.name}: {_oiio.geterror() or 'unknown format'}")
        s = inp.spec()
        if s.width <= 0 or s.height <= 0 or max(s.width, s.height) > MAX_SIDE or s.nchannels <= 0:
            inp.close()
            raise error(f"the {what} {p.name} has an unusable size {s.width}×{s.height}×{s.nchannels}")
        size, nch = (int(s.width), int(s.height)), int(s.nchannels)

        def oiio_bands(rows: int):
            try:
                for y in range(0, size[1], rows):
                    y1 = min(size[1], y + rows)
                    px = inp.read_scanlines(0, 0, y, y1, 0, 0, nch, "float")
                    if px is None or np.size(px) != (y1 - y) * size[0] * nch:
                        raise error(f"cannot decode the {what} {p.name}: {inp.geterror() or 'truncated'}")
                    yield y, np.asarray(px, dtype=np.float32).reshape(y1 - y, size[0], nch)
            finally:
                inp.close()

        return size, nch, oiio_bands
    try:
        img = bpy.data.images.load(str(p), check_existing=False)
    except RuntimeError as exc:
        raise error(f"cannot read the {what} {p.name}: {exc}") from None
    try:
        w, h = img.size
        if w <= 0 or h <= 0 or max(w, h) > MAX_SIDE:
            raise error(f"the {what} {p.name} has an unusable size {w}×{h}")
        px = fit_io.image_pixels(img)
    finally:
        bpy.data.images.remove(img)

    def array_bands(rows: int):
        for y in range(0, px.shape[0], rows):
            yield y, px[y : y + rows]

    return (int(w), int(h)), int(px.shape[2]), array_bands


def _target(size: tuple[int, int], want: tuple[int, int] | None, what: str, error) -> tuple[int, int]:
    if want is None:
        return size
    want = (int(want[0]), int(want[1]))
    if not (1 <= want[0] <= size[0] and 1 <= want[1] <= size[1]):
        raise error(f"cannot scale the {what} of {size[0]}×{size[1]} px to {want[0]}×{want[1]} px")
    return want


def read_image(path, size: tuple[int, int] | None = None) -> np.ndarray:
    """The photo as (h, w, 3) float32 RGB (grey images repeated to three channels, a grey + alpha image's grey
    too), box-downscaled to ``size`` (w, h) when given (the fit's working size), else at its own size."""
    full, nch, bands = _bands(path, FitImageError, "image")
    size = _target(full, size, "image", FitImageError)
    colour = 1 if nch <= 2 else 3  # grey, grey + alpha: one colour channel
    down = BoxDownscaler(full, size, colour)
    for y, band in bands(down.band_rows()):
        down.add(y, np.nan_to_num(band[:, :, :colour], nan=0.0, posinf=1.0, neginf=0.0))
    px = down.result()
    if colour == 1:
        px = np.repeat(px, 3, axis=2)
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
        if s.width <= 0 or s.height <= 0 or max(s.width, s.height) > MAX_SIDE:
            raise FitImageError(f"the image {p.name} has an unusable size {s.width}×{s.height}")
        return int(s.width), int(s.height)
    h, w = read_image(p).shape[:2]
    return w, h


def read_mask(path, size: tuple[int, int] | None = None, work_size: tuple[int, int] | None = None) -> np.ndarray:
    """A person mask as (h, w) bool: non-zero = person (the alpha channel if the other channels are
    constant, else any colour channel). ``size`` (W, H) must match when given; ``work_size`` box-downscales it
    (a working pixel is the person's when most of its box is)."""
    full, nch, bands = _bands(path, FitMaskError, "mask")
    if size is not None and full != tuple(size):
        raise FitMaskError(f"the mask is {full[0]}×{full[1]} px but the image is {size[0]}×{size[1]} px")
    work = _target(full, work_size, "mask", FitMaskError)
    has_alpha = nch in (2, 4)
    colour = nch - 1 if has_alpha else min(3, nch)
    down = BoxDownscaler(full, work, 2)  # (any colour channel > 0, alpha > 0) per source pixel
    lo, hi = np.inf, -np.inf
    for y, band in bands(down.band_rows()):
        band = np.nan_to_num(band)
        c = band[:, :, :colour]
        lo, hi = min(lo, float(c.min())), max(hi, float(c.max()))
        alpha = band[:, :, -1] > 0 if has_alpha else np.zeros(band.shape[:2], dtype=bool)
        down.add(y, np.stack([(c > 0).any(axis=2), alpha], axis=2))
    share = down.result()[:, :, 1 if has_alpha and lo == hi else 0]
    if not share.any():
        raise FitMaskError("the mask is empty (no non-zero pixel)")
    m = share > 0.5 if work != full else share > 0
    if not m.any():
        raise FitMaskError(f"the mask's person is too small to see at the fit's working size {work[0]}×{work[1]} px")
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
