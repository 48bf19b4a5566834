"""Run the solver with single-threaded BLAS.

The solver's matrices are small (≤ ~300 columns, 4×4 transforms): OpenBLAS threads only add
overhead there, and on a loaded machine (2 cores shared by many jobs) its spinning threads made a
fit 2–3× slower in wall time and 2× in CPU time (measured: 7.6 → 3.9 s CPU for one photo).
numpy's bundled OpenBLAS is switched to one thread for each solver step and restored afterwards;
when it cannot be found (another BLAS, another platform) nothing happens.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Iterator

import numpy as np

__all__ = ["single_threaded_blas"]

_SET = ("openblas_set_num_threads64_", "openblas_set_num_threads", "scipy_openblas_set_num_threads64_")
_GET = ("openblas_get_num_threads64_", "openblas_get_num_threads", "scipy_openblas_get_num_threads64_")
_FNS: tuple | None = None
_SEARCHED = False


def _candidates() -> list[str]:
    out = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:  # Linux: the libraries already loaded
            out = sorted({line.split()[-1] for line in fh if "openblas" in line.lower() and "/" in line})
    except OSError:
        pass
    base = os.path.dirname(os.path.dirname(np.__file__))
    for pattern in ("numpy.libs/*openblas*", "numpy/.dylibs/*openblas*", "numpy/../numpy.libs/*openblas*"):
        out.extend(glob.glob(os.path.join(base, pattern)))
    return out


def _find():
    global _FNS, _SEARCHED
    if _SEARCHED:
        return _FNS
    _SEARCHED = True
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for s, g in zip(_SET, _GET):
            if hasattr(lib, s) and hasattr(lib, g):
                set_fn, get_fn = getattr(lib, s), getattr(lib, g)
                set_fn.argtypes, set_fn.restype = [ctypes.c_int], None
                get_fn.argtypes, get_fn.restype = [], ctypes.c_int
                _FNS = (get_fn, set_fn)
                return _FNS
    return None


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    fns = _find()
    if fns is None:
        yield
        return
    get_fn, set_fn = fns
    try:
        n = int(get_fn())
    except Exception:  # noqa: BLE001 - never let a BLAS probe break a fit
        yield
        return
    if n <= 1:
        yield
        return
    set_fn(1)
    try:
        yield
    finally:
        set_fn(n)
