"""Model parameters.

Every field defaults to "all zeros"; a shorter vector than the model's count means the remaining
entries are zero (so ``Params(shape=[1.0])`` sets the first shape component only).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .errors import ParamsError

__all__ = ["Params"]


def _vec(x: Any) -> np.ndarray:
    return np.asarray(x if x is not None else [], dtype=np.float64).reshape(-1)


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
        self.shape = _vec(self.shape)
        self.expression = _vec(self.expression)
        self.skeleton = _vec(self.skeleton)
        self.skeletal_attributes = _vec(self.skeletal_attributes)
        pose = np.asarray(self.pose if self.pose is not None else np.zeros((0, 3)), dtype=np.float64)
        if pose.ndim == 1:
            if pose.size % 3:
                raise ParamsError("pose must have shape (J, 3)")
            pose = pose.reshape(-1, 3)
        if pose.ndim != 2 or pose.shape[1] != 3:
            raise ParamsError(f"pose must have shape (J, 3), got {pose.shape}")
        self.pose = pose
        self.global_rotation = _vec(self.global_rotation) if np.size(self.global_rotation) else np.zeros(3)
        self.global_translation = _vec(self.global_translation) if np.size(self.global_translation) else np.zeros(3)
        if self.global_rotation.size != 3 or self.global_translation.size != 3:
            raise ParamsError("global_rotation and global_translation must have 3 entries")

    # ------------------------------------------------------------------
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
        """Full-size copy for ``model`` (zero padded). Raises :class:`ParamsError` if too long."""

        def pad(name: str, v: np.ndarray, n: int) -> np.ndarray:
            if v.size > n:
                raise ParamsError(f"{name} has {v.size} entries but the model has {n}")
            out = np.zeros(n)
            out[: v.size] = v
            return out

        pose = self.pose
        if pose.shape[0] > model.num_joints:
            raise ParamsError(f"pose has {pose.shape[0]} joints but the model has {model.num_joints}")
        full_pose = np.zeros((model.num_joints, 3))
        full_pose[: pose.shape[0]] = pose
        return Params(
            shape=pad("shape", self.shape, model.num_shape),
            expression=pad("expression", self.expression, model.num_expression),
            skeleton=pad("skeleton", self.skeleton, model.num_skeleton),
            skeletal_attributes=pad("skeletal_attributes", self.skeletal_attributes, model.num_attributes),
            pose=full_pose,
            global_rotation=self.global_rotation.copy(),
            global_translation=self.global_translation.copy(),
        )

    def copy(self) -> Params:
        return Params(**{f.name: np.array(getattr(self, f.name), copy=True) for f in fields(self)})

    def to_dict(self) -> dict[str, list]:
        return {f.name: np.asarray(getattr(self, f.name)).tolist() for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Params:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ParamsError(f"unknown parameter field(s): {', '.join(sorted(unknown))}")
        return cls(**{k: np.asarray(v, dtype=np.float64) for k, v in data.items()})

    def stable_hash(self) -> str:
        """Hash of the values (for change detection); equal values give equal hashes."""
        h = hashlib.blake2b(digest_size=16)
        for f in fields(self):
            a = np.ascontiguousarray(getattr(self, f.name), dtype=np.float64)
            h.update(f.name.encode())
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        return h.hexdigest()

    def allclose(self, other: Params, atol: float = 1e-9) -> bool:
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
