"""Model parameters.

Every field defaults to "all zeros"; a shorter vector than the model's count means the remaining
entries are zero (so ``Params(shape=[1.0])`` sets the first shape component only).

Every value is checked where it enters: the constructor (so ``from_dict``, ``copy`` and ``coerce`` too) and
again by :meth:`Params.resolved`, because the fields are plain attributes a caller may reassign or edit in place
and ``resolved`` is what every evaluation and the Blender layer go through. Accepted: Python and numpy ints
and floats, and (nested) sequences or arrays of them, all finite. Anything else raises :class:`ParamsError`
naming the field (``.field``): NaN/inf (naming the entry), strings, complex numbers, ragged sequences, ``None``
inside a sequence, dicts, and booleans (a flag where a number belongs is a bug, e.g. a mask passed as ``shape``:
write 0.0/1.0). Why so strict: these values go into Blender properties and pose bones, where one NaN on the
root joint silently turns every evaluated vertex into NaN, and a raw numpy ``ValueError`` deep in the engine
does not tell the user which value was wrong.

``RANGES`` documents the values inside which :meth:`Model.forward` is finite for every combination (tested
at the limits in ``tests/unit/test_params.py``); they equal the Blender property limits. Values outside are
accepted by the core (the model is defined for any finite value), clamped by Blender, and ``Model.forward``
raises ``ParamsError`` instead of returning a non-finite body when such a value overflows.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from . import ranges
from .errors import ParamsError

__all__ = ["RANGES", "Params"]

# field -> (lo, hi) inside which every combination evaluates to a finite body; None = any finite value.
# The Blender property limits (core/ranges.py, one source). Angles are radians; the translation is
# metres (vertices are float32: beyond ~1 km from the origin they lose millimetres).
RANGES: dict[str, tuple[float, float] | None] = {
    "shape": ranges.SHAPE_RANGE,
    "expression": ranges.EXPRESSION_RANGE,
    "skeleton": ranges.LATENT_RANGE,
    "skeletal_attributes": ranges.ATTRIBUTE_RANGE,
    "pose": None,
    "global_rotation": None,
    "global_translation": (-1.0e6, 1.0e6),
}

_REJECTED_TYPES = (str, bytes, bytearray, Mapping, set, frozenset, complex)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _holds_bool(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_holds_bool(v) for v in value)
    return False


def _numbers(name: str, value: Any) -> np.ndarray:
    """A finite float64 array (a copy) of ``value``, or ParamsError naming ``name``."""
    if value is None:
        return np.zeros(0)
    if isinstance(value, _REJECTED_TYPES):
        raise ParamsError(f"{name} must be numbers, got {type(value).__name__} {_short(value)}", name)
    if _holds_bool(value):
        raise ParamsError(f"{name}: booleans are not parameter values (write 0.0 / 1.0)", name)
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise ParamsError(f"{name} must be a (J, 3) or flat sequence of numbers: {exc}", name) from None
    kind = arr.dtype.kind
    if kind == "b":
        raise ParamsError(f"{name}: booleans are not parameter values (write 0.0 / 1.0)", name)
    if kind == "c":
        raise ParamsError(f"{name}: complex numbers are not parameter values", name)
    if kind not in "iuf":
        what = "ragged or holds non-numbers" if kind == "O" else f"dtype {arr.dtype}"
        raise ParamsError(f"{name} must be numbers ({what}: {_short(value)})", name)
    out = np.array(arr, dtype=np.float64)  # always a copy: never alias the caller's array
    bad = ~np.isfinite(out)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"[{', '.join(map(str, idx))}]" if idx else ""
        raise ParamsError(f"{name}{where} is {out[idx]}: parameters must be finite", name)
    return out


def _vector(name: str, value: Any) -> np.ndarray:
    out = _numbers(name, value)
    if out.ndim > 1:
        raise ParamsError(f"{name} must be a vector, got an array of shape {out.shape}", name)
    return out.reshape(-1)


def _pose(value: Any) -> np.ndarray:
    out = _numbers("pose", value)
    if out.size == 0:
        return np.zeros((0, 3))
    if out.ndim == 1 and out.size % 3 == 0:
        out = out.reshape(-1, 3)
    if out.ndim != 2 or out.shape[1] != 3:
        raise ParamsError(f"pose must have shape (J, 3) (Euler XYZ per joint), got {out.shape}", "pose")
    return out


def _triple(name: str, value: Any) -> np.ndarray:
    out = _vector(name, value)
    if out.size == 0:
        return np.zeros(3)
    if out.size != 3:
        raise ParamsError(f"{name} must have 3 entries, got {out.size}", name)
    return out


def _checked(name: str, value: Any) -> np.ndarray:
    if name == "pose":
        return _pose(value)
    if name in ("global_rotation", "global_translation"):
        return _triple(name, value)
    return _vector(name, value)


@dataclass
class Params:
    """Parameters of one body.

    Attributes
    ----------
    shape : (S,) surface shape coefficients β^s (unit variance)
    expression : (E,) expression coefficients β^f (0..1 typical, may exceed)
    skeleton : (K,) skeletal latents β^k (unit variance)
    skeletal_attributes : (A,) direct offsets ℓ_direct added to the attributes
        (scale attributes in log2 units, length attributes as fractions of the rest bone)
    pose : (J, 3) Euler XYZ per joint, radians, applied after the rest rotation
    global_rotation : (3,) Euler XYZ of the whole body about the world origin, radians
    global_translation : (3,) metres
    """

    shape: np.ndarray = field(default_factory=lambda: np.zeros(0))
    expression: np.ndarray = field(default_factory=lambda: np.zeros(0))
    skeleton: np.ndarray = field(default_factory=lambda: np.zeros(0))
    skeletal_attributes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    global_rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    global_translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        for f in fields(self):
            setattr(self, f.name, _checked(f.name, getattr(self, f.name)))

    @classmethod
    def _trusted(cls, **values: np.ndarray) -> Params:
        """Build from arrays already checked (skips a second validation)."""
        out = object.__new__(cls)
        for k, v in values.items():
            setattr(out, k, v)
        return out

    # ------------------------------------------------------------------
    @classmethod
    def coerce(cls, value: Any, *, allow_none: bool = False) -> Params:
        """``value`` as Params: a Params (as is), or a dict of its fields (:meth:`from_dict`); ``None`` gives
        the zero parameters only when ``allow_none`` (``Model.forward()``). Anything else: ParamsError."""
        if isinstance(value, Params):
            return value
        if isinstance(value, Mapping):
            return cls.from_dict(value)
        if value is None and allow_none:
            return cls()
        raise ParamsError(f"expected Params or a dict of its fields, got {type(value).__name__} {_short(value)}")

    @classmethod
    def zeros(cls, model: Any) -> Params:
        return cls(
            shape=np.zeros(model.num_shape),
            expression=np.zeros(model.num_expression),
            skeleton=np.zeros(model.num_skeleton),
            skeletal_attributes=np.zeros(model.num_attributes),
            pose=np.zeros((model.num_joints, 3)),
        )

    def resolved(self, model: Any) -> Params:
        """Full-size copy for ``model`` (zero padded), every field checked again (a caller may have reassigned
        or edited one since construction). Raises :class:`ParamsError` if malformed or too long."""
        sizes = {
            "shape": model.num_shape,
            "expression": model.num_expression,
            "skeleton": model.num_skeleton,
            "skeletal_attributes": model.num_attributes,
        }
        out: dict[str, np.ndarray] = {}
        for f in fields(self):
            v = _checked(f.name, getattr(self, f.name))
            if f.name in sizes:
                n = sizes[f.name]
                if v.size > n:
                    raise ParamsError(f"{f.name} has {v.size} entries but the model has {n}", f.name)
                full = np.zeros(n)
                full[: v.size] = v
                v = full
            elif f.name == "pose":
                if v.shape[0] > model.num_joints:
                    raise ParamsError(f"pose has {v.shape[0]} joints but the model has {model.num_joints}", "pose")
                full = np.zeros((model.num_joints, 3))
                full[: v.shape[0]] = v
                v = full
            out[f.name] = v
        return Params._trusted(**out)

    def outside_ranges(self) -> list[str]:
        """Fields with a value outside :data:`RANGES`, described (empty when all are inside)."""
        out = []
        for f in fields(self):
            lim = RANGES.get(f.name)
            v = np.asarray(getattr(self, f.name), dtype=np.float64)
            if lim is None or not v.size:
                continue
            lo, hi = lim
            if v.min() < lo or v.max() > hi:
                out.append(f"{f.name} (documented range [{lo:g}, {hi:g}], got {v.min():g}..{v.max():g})")
        return out

    def copy(self) -> Params:
        return Params(**{f.name: np.array(getattr(self, f.name), copy=True) for f in fields(self)})

    def to_dict(self) -> dict[str, list]:
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Params:
        """From a dict of field names to values (``to_dict`` output, JSON); values are checked like the
        constructor's."""
        if not isinstance(data, Mapping):
            raise ParamsError(f"expected a dict of Params fields, got {type(data).__name__} {_short(data)}")
        known = {f.name for f in fields(cls)}
        unknown = [str(k) for k in data if k not in known]
        if unknown:
            raise ParamsError(f"unknown parameter field(s): {', '.join(sorted(unknown))}")
        return cls(**dict(data))

    def stable_hash(self) -> str:
        """Hash of the values (for change detection); equal values give equal hashes."""
        h = hashlib.blake2b(digest_size=16)
        for f in fields(self):
            a = np.ascontiguousarray(getattr(self, f.name), dtype=np.float64)
            h.update(f.name.encode())
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        return h.hexdigest()

    def allclose(self, other: Params | Mapping[str, Any], atol: float = 1e-9) -> bool:
        other = Params.coerce(other)
        for f in fields(self):
            a, b = np.asarray(getattr(self, f.name)), np.asarray(getattr(other, f.name))
            n = max(a.shape[0] if a.ndim else 0, b.shape[0] if b.ndim else 0)
            if a.ndim == 2 or b.ndim == 2:
                aa = np.zeros((n, 3))
                aa[: a.shape[0]] = a.reshape(-1, 3)
                bb = np.zeros((n, 3))
                bb[: b.shape[0]] = b.reshape(-1, 3)
            else:
                aa = np.zeros(n)
                aa[: a.size] = a
                bb = np.zeros(n)
                bb[: b.size] = b
            if not np.allclose(aa, bb, atol=atol):
                return False
        return True
