"""Synthetic fitting scenes with known answers (benchmark and tests): a sampled identity, a random
plausible pose, a random camera around the body, and the exact projected keypoints.

Poses are drawn per joint inside a fraction of the model's pose limits, biased towards zero
(``u^1.5``), with a light finger curl the fitter never sees (no keypoint is on a finger), so the
77-joint errors include what a real photo would not tell either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import Params
from .camera import Camera, focal_mm_to_px
from .keypoint_maps import Keypoints2D, model_points
from .points import evaluate_body
from .solver import fit_pose_joints

__all__ = ["SyntheticScene", "look_at", "random_pose", "synthetic_scene"]

_FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def random_pose(model, rng: np.random.Generator, amount: float = 0.45) -> np.ndarray:
    """(J, 3) pose: body joints within ``amount`` of their limits (biased to 0), fingers lightly curled."""
    J = model.num_joints
    pose = np.zeros((J, 3))
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((J, 3), -0.5)), dtype=np.float64)
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((J, 3), 0.5)), dtype=np.float64)
    for j in fit_pose_joints(model):
        u = rng.uniform(-1.0, 1.0, 3)
        mag = np.abs(u) ** 1.5
        pose[j] = np.where(u >= 0, mag * hi[j], mag * -lo[j] * -1.0) * amount
    for j, name in enumerate(model.joint_names):
        if any(f in name for f in _FINGERS) and "meta" not in name:
            pose[j, 0] = rng.uniform(0.0, 0.25) * (0.5 if "thumb" in name else 1.0)
    return np.clip(pose, lo, hi)


def look_at(location: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world matrix of a Blender camera at ``location`` looking at ``target`` (−Z forward, +Y up)."""
    loc = np.asarray(location, dtype=np.float64)
    fwd = np.asarray(target, dtype=np.float64) - loc
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.asarray(up, dtype=np.float64))
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, fwd)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, cam_up, -fwd, loc
    return m


@dataclass
class SyntheticScene:
    params: Params
    camera: Camera
    keypoints: Keypoints2D
    vertices: np.ndarray  # (V, 3) float32 ground-truth surface
    joints: np.ndarray  # (J, 3)
    seed: int


def synthetic_scene(
    model,
    seed: int,
    size: int = 512,
    fmt: str = "blazepose33",
    focal_mm: tuple[float, float] = (35.0, 85.0),
    elevation_deg: float = 15.0,
    fill: tuple[float, float] = (0.65, 0.85),
    noise_px: float = 0.0,
) -> SyntheticScene:
    """One scene: identity ``Model.sample_params(seed)``, random pose, camera 35–85 mm, azimuth all
    round, elevation ±15°, the body filling 65–85 % of the image height; exact keypoints (+ noise)."""
    rng = np.random.default_rng(seed)
    p = model.sample_params(seed).resolved(model)
    p.pose = random_pose(model, rng)
    out = model.forward(p)
    verts = out.vertices
    lo, hi = verts.min(0).astype(np.float64), verts.max(0).astype(np.float64)
    centre = 0.5 * (lo + hi)
    height = float(hi[2] - lo[2])
    f_mm = rng.uniform(*focal_mm)
    f = focal_mm_to_px(f_mm, size, size)
    az = rng.uniform(0, 2 * np.pi)
    el = np.radians(rng.uniform(-elevation_deg, elevation_deg))
    dist = f * height / (rng.uniform(*fill) * size) + 0.3
    direction = np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    loc = centre + dist * direction
    m = look_at(loc, centre + rng.normal(0, 0.02, 3))
    cam = Camera(f, size, size, m)
    pts, _, _ = model_points(model, fmt)
    body = evaluate_body(model, p)
    uv = cam.project(pts.positions(body))
    if noise_px > 0:
        uv = uv + rng.normal(0.0, noise_px, uv.shape)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < size) & (uv[:, 1] >= 0) & (uv[:, 1] < size)
    kp = Keypoints2D(fmt, uv, np.where(inside, 1.0, 0.0))
    return SyntheticScene(p, cam, kp, verts, out.joint_positions, seed)
