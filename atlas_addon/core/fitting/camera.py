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

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..rotation import euler_xyz_to_matrix

__all__ = ["SENSOR_MM", "Camera", "default_camera_matrix", "focal_mm_to_px", "focal_px_to_mm"]

SENSOR_MM = 36.0


def focal_mm_to_px(focal_mm: float, width: int, height: int) -> float:
    """Focal length in pixels of a lens on a 36 mm sensor spanning the larger image side."""
    return float(focal_mm) / SENSOR_MM * max(int(width), int(height))


def focal_px_to_mm(focal_px: float, width: int, height: int) -> float:
    return float(focal_px) * SENSOR_MM / max(int(width), int(height))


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
