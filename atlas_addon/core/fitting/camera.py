"""The fitting camera: a Blender camera, exactly.

``matrix_world`` maps camera-local to world; the camera looks down its local −Z with +Y up; pinhole
with the principal point at the image centre. A world point p projects to pixel (u, v) (origin
top-left, v down)::

    p_c = inv(matrix_world) · p
    u = W/2 + f · p_c.x / (−p_c.z)
    v = H/2 − f · p_c.y / (−p_c.z)

In Blender: ``lens = f · 36 / max(W, H)`` mm with ``sensor_width = 36`` and ``sensor_fit = 'AUTO'``
(the sensor spans the larger image side), no shift. ``fit.json`` stores exactly these numbers.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import FocalLengthError
from ..rotation import euler_xyz_to_matrix

__all__ = [
    "FIT_MAX_PIXELS",
    "FIT_MAX_SIDE",
    "FOCAL_MM_RANGE",
    "SENSOR_MM",
    "Camera",
    "check_focal_px",
    "default_camera_matrix",
    "focal_mm_to_px",
    "focal_px_to_mm",
    "rescale_pixels",
    "working_size",
]

SENSOR_MM = 36.0
# Lenses a photo can have been taken with, on the 36 mm sensor: beyond these the solver still "converges" (a 1e-9 px
# focal gave a 34 px keypoint error, 1e12 px one of 2e9 px) but to nothing a camera could have produced.
FOCAL_MM_RANGE = (1.0, 5000.0)


def focal_mm_to_px(focal_mm: float, width: int, height: int) -> float:
    """Focal length in pixels of a lens on a 36 mm sensor spanning the larger image side."""
    return float(focal_mm) / SENSOR_MM * max(int(width), int(height))


def focal_px_to_mm(focal_px: float, width: int, height: int) -> float:
    return float(focal_px) * SENSOR_MM / max(int(width), int(height))


def check_focal_px(focal_px: Any, width: int | None = None, height: int | None = None) -> float:
    """``focal_px`` as a float, or :class:`FocalLengthError` naming the problem: not a real number (a string, a
    bool), not finite, not positive, or (with the image size) a lens outside :data:`FOCAL_MM_RANGE`."""
    if isinstance(focal_px, bool) or not isinstance(focal_px, numbers.Real):
        raise FocalLengthError(f"focal length must be a number of pixels, got {focal_px!r}")
    f = float(focal_px)
    if not (math.isfinite(f) and f > 0):
        raise FocalLengthError(f"focal length must be a positive number of pixels, got {focal_px!r}")
    if width is not None and height is not None:
        lo, hi = (focal_mm_to_px(mm, width, height) for mm in FOCAL_MM_RANGE)
        if not lo <= f <= hi:
            raise FocalLengthError(
                f"focal length {f:g} px is a {focal_px_to_mm(f, width, height):.3g} mm lens on a 36 mm sensor for "
                f"this {width}×{height} px image; expected {FOCAL_MM_RANGE[0]:g}–{FOCAL_MM_RANGE[1]:g} mm "
                f"({lo:.1f}–{hi:.0f} px)"
            )
    return f


# The fit works on the photo scaled down to this longer side. Its pixel-unit settings (robust σ, outline sampling)
# are tuned at 512 px; at full phone resolution (12 MP) the silhouette stage fitted worse (IoU 0.96 -> 0.87 at
# 3072²), took 10× longer and a 97 KB PNG declaring 10000×10000 px took 11 GB. The camera that comes out is the same
# lens at the photo's own resolution (:func:`rescale_pixels`, :meth:`Camera.rescaled`): projection is exact under it.
FIT_MAX_SIDE = 1024
FIT_MAX_PIXELS = 4096 * 4096  # a tiny person in a huge photo keeps >= min_person_px only up to this working size


def working_size(
    width: int, height: int, person_px: float | None = None, min_person_px: float = 0.0, max_side: int = FIT_MAX_SIDE
) -> tuple[int, int]:
    """The (width, height) a ``width``×``height`` photo is fitted at: its longer side scaled down to ``max_side``,
    but never so far that a person ``person_px`` tall gets shorter than ``min_person_px`` (nor above the photo's
    own size or :data:`FIT_MAX_PIXELS`)."""
    width, height = int(width), int(height)
    longest = max(width, height)
    scale = min(1.0, max_side / longest)
    if person_px is not None and person_px > 0 and min_person_px > 0:
        scale = min(1.0, max(scale, min_person_px / person_px))
    scale = min(scale, (FIT_MAX_PIXELS / (width * height)) ** 0.5)
    if scale >= 1.0:
        return width, height
    return max(1, round(width * scale)), max(1, round(height * scale))


def rescale_pixels(xy: np.ndarray, src_size: tuple[int, int], dst_size: tuple[int, int]) -> np.ndarray:
    """Pixel positions (N, 2) of a ``src_size`` image in the same photo at ``dst_size`` (W, H): the scale of the
    longer side about the image centres, which is what the camera's focal length scales by (the principal point
    is the centre): projecting with :meth:`Camera.rescaled` gives exactly these positions."""
    s = max(dst_size) / max(src_size)
    c0 = np.array([src_size[0], src_size[1]], dtype=np.float64) / 2
    c1 = np.array([dst_size[0], dst_size[1]], dtype=np.float64) / 2
    return (np.asarray(xy, dtype=np.float64) - c0) * s + c1


def default_camera_matrix() -> np.ndarray:
    """The camera the solver works with: at the world origin, looking along world +Y, +Z up.

    A character at rest faces −Y, so at yaw 0 it looks into this camera. The result is moved
    afterwards (:meth:`Camera.moved`) so the character stands at the origin.
    """
    m = np.eye(4)
    m[:3, :3] = euler_xyz_to_matrix(np.array([np.pi / 2, 0.0, 0.0]))
    return m


@dataclass
class Camera:
    focal_px: float
    width: int
    height: int
    matrix_world: np.ndarray = field(default_factory=default_camera_matrix)

    def __post_init__(self) -> None:
        self.focal_px = float(self.focal_px)
        self.width = int(self.width)
        self.height = int(self.height)
        self.matrix_world = np.asarray(self.matrix_world, dtype=np.float64).reshape(4, 4)

    def rescaled(self, width: int, height: int) -> Camera:
        """The same lens and pose for the photo at another resolution (focal × the longer sides' ratio)."""
        s = max(int(width), int(height)) / max(self.width, self.height)
        return Camera(self.focal_px * s, width, height, self.matrix_world.copy())

    # -------------------------------------------------------------- transforms
    @property
    def rotation(self) -> np.ndarray:
        """Camera-to-world rotation (columns: camera X, Y, Z in world)."""
        return self.matrix_world[:3, :3]

    @property
    def location(self) -> np.ndarray:
        return self.matrix_world[:3, 3]

    @property
    def focal_mm(self) -> float:
        return focal_px_to_mm(self.focal_px, self.width, self.height)

    def _inverse(self) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of ``inv(matrix_world)`` (general 4×4 inverse: a user's camera may carry scale)."""
        cached = getattr(self, "_inv_cache", None)
        if cached is None or not np.array_equal(cached[0], self.matrix_world):
            inv = np.linalg.inv(self.matrix_world)
            cached = (self.matrix_world.copy(), inv[:3, :3].copy(), inv[:3, 3].copy())
            self._inv_cache = cached
        return cached[1], cached[2]

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> camera-local (N, 3) (``inv(matrix_world) · p``)."""
        rc, tc = self._inverse()
        p = np.asarray(points, dtype=np.float64)
        return p @ rc.T + tc

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> pixels (N, 2), origin top-left, v down."""
        pc = self.to_camera(points)
        depth = -pc[:, 2]
        u = self.width / 2 + self.focal_px * pc[:, 0] / depth
        v = self.height / 2 - self.focal_px * pc[:, 1] / depth
        return np.stack([u, v], axis=1)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Distance along the viewing direction (N,) (positive in front of the camera)."""
        return -self.to_camera(points)[:, 2]

    def project_jacobian(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pixels (N, 2), d pixel / d world point (N, 2, 3), d pixel / d log f (N, 2))."""
        rc, tc = self._inverse()
        pc = np.asarray(points, dtype=np.float64) @ rc.T + tc
        x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
        z = np.where(np.abs(z) < 1e-9, -1e-9, z)
        f = self.focal_px
        u = self.width / 2 - f * x / z
        v = self.height / 2 + f * y / z
        dc = np.zeros((pc.shape[0], 2, 3))
        dc[:, 0, 0] = -f / z
        dc[:, 0, 2] = f * x / z**2
        dc[:, 1, 1] = f / z
        dc[:, 1, 2] = -f * y / z**2
        dlogf = np.stack([-f * x / z, f * y / z], axis=1)
        return np.stack([u, v], axis=1), dc @ rc, dlogf

    def ray_point(self, uv: np.ndarray, depth: float) -> np.ndarray:
        """World point at ``depth`` along the ray through pixel ``uv``."""
        uv = np.asarray(uv, dtype=np.float64)
        x = (uv[0] - self.width / 2) * depth / self.focal_px
        y = -(uv[1] - self.height / 2) * depth / self.focal_px
        return self.matrix_world[:3, :3] @ np.array([x, y, -depth]) + self.matrix_world[:3, 3]

    def moved(self, transform: np.ndarray) -> Camera:
        """The same camera after a rigid world transform (4, 4) applied to the whole scene."""
        return Camera(self.focal_px, self.width, self.height, np.asarray(transform) @ self.matrix_world)

    # -------------------------------------------------------------- serialisation (fit.json)
    def to_dict(self) -> dict[str, Any]:
        return {
            "focal_px": self.focal_px,
            "width": self.width,
            "height": self.height,
            "matrix_world": [[float(x) for x in row] for row in self.matrix_world],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Camera:
        return cls(data["focal_px"], data["width"], data["height"], np.asarray(data["matrix_world"]))
