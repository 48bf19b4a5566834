"""Body measurements from the skeleton (no bpy), cheap enough for a UI panel.

All measurements use the shaped skeleton in its rest pose (pose and global transform ignored), so
they describe the body, not the current pose:

* **height**: top of the head to the sole. Skeleton landmarks (highest head point, lowest foot point)
  plus the soft tissue above/below them, calibrated once per model on the mean body's mesh and
  scaled with the skeleton's extent.
* **arm span**: fingertip to fingertip with straight, horizontal arms: the distance between the
  shoulder joints plus both arms' chain lengths from the shoulder to the fingertip (middle finger end
  site when present).
* **leg length**: height of the hip joint centres above the sole (mean of left and right).
* **shoulder width**: distance between the left and right shoulder joint centres.

:class:`Measurer` precomputes the landmarks of a model; :meth:`Measurer.measure` costs one forward
kinematics pass (~0.1 ms for 77 joints) and results are cached by a hash of the skeleton parameters.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import asdict, dataclass

import numpy as np

from . import caches
from .naming import joint_region, joint_side, name_tokens
from .params import Params
from .posing import arm_chains

__all__ = ["Measurements", "Measurer", "measure", "skeleton_key"]


@dataclass(frozen=True)
class Measurements:
    """Body measurements in metres."""

    height: float
    arm_span: float
    leg_length: float
    shoulder_width: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def cm(self) -> dict[str, float]:
        return {k: 100.0 * v for k, v in asdict(self).items()}


def skeleton_key(skeleton: np.ndarray, attributes: np.ndarray) -> bytes:
    """Cache key of the skeleton parameters."""
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(skeleton, dtype=np.float64).tobytes())
    h.update(b"|")
    h.update(np.ascontiguousarray(attributes, dtype=np.float64).tobytes())
    return h.digest()


class Measurer:
    """Landmarks of one model and a small LRU cache of measurements."""

    CACHE_SIZE = 64

    def __init__(self, model):
        self.model = model
        J = model.num_joints
        names = list(model.joint_names) + list(model.end_site_names)
        parents = list(model.joint_parents) + [int(p) for p in model.end_site_parents]
        self._names = names
        # region of every point (end sites take their joint's region unless their name says otherwise)
        regions: list[str] = []
        for i, n in enumerate(names):
            r = joint_region(n)
            if r is None:
                p = int(parents[i])
                r = regions[p] if 0 <= p < len(regions) else "torso"
            regions.append(r)
        self._regions = regions
        non_root = [i for i in range(len(names)) if not (i < J and int(model.joint_parents[i]) < 0)]
        tops = [i for i in non_root if "head" in name_tokens(names[i]) or regions[i] == "face"]
        feet = [i for i in non_root if regions[i] == "legs"]
        self._top = np.array(tops or non_root, dtype=np.int64)
        self._bottom = np.array(feet or non_root, dtype=np.int64)
        self._shoulders = {c.side: c for c in arm_chains(model)}
        self._arm_paths = {side: self._arm_path(c) for side, c in self._shoulders.items()}
        self._hips = [
            j
            for j in range(J)
            if {"hip", "thigh", "upleg", "upperleg"} & set(name_tokens(names[j]))
            and "twist" not in name_tokens(names[j])
            and joint_side(names[j])
        ]
        self._cache: OrderedDict[bytes, Measurements] = OrderedDict()
        self._margin_top, self._margin_bottom, self._extent0 = self._calibrate()

    # -------------------------------------------------------------- landmarks
    def _arm_path(self, chain) -> list[int]:
        """Point indices from the shoulder to the fingertip."""
        m = self.model
        J = m.num_joints
        end = -1
        for s, nm in enumerate(m.end_site_names):  # middle fingertip end site of this side
            if joint_side(nm) == chain.side and "middle" in name_tokens(nm):
                end = J + s
        if end < 0:
            end = self._farthest_leaf(chain.upper)
        path = [end]
        j = int(m.end_site_parents[end - J]) if end >= J else int(m.joint_parents[end])
        while j >= 0 and j != chain.upper:
            path.append(j)
            j = int(m.joint_parents[j])
        path.append(chain.upper)
        return path[::-1]

    def _farthest_leaf(self, start: int) -> int:
        """The point (joint or J + end site) of ``start``'s subtree farthest from it at rest."""
        m = self.model
        J = m.num_joints
        state = m.rest
        pts = state.translations
        if m.end_site_parents.size:
            pts = np.concatenate([pts, m.end_site_positions(state)])
        owner = list(range(J)) + [int(p) for p in m.end_site_parents]
        best, best_d = start, -1.0
        for i in range(pts.shape[0]):
            k = owner[i]
            while k >= 0 and k != start:
                k = int(m.joint_parents[k])
            if k == start:
                d = float(np.linalg.norm(pts[i] - pts[start]))
                if d > best_d:
                    best, best_d = i, d
        return best

    # -------------------------------------------------------------- evaluation
    def _points(self, params: Params) -> np.ndarray:
        m = self.model
        p = params.resolved(m)
        q = Params(skeleton=p.skeleton, skeletal_attributes=p.skeletal_attributes)
        state = m.skeleton(q)
        if m.end_site_parents.size:
            return np.concatenate([state.translations, m.end_site_positions(state)])
        return state.translations

    def _calibrate(self) -> tuple[float, float, float]:
        m = self.model
        out = m.forward(Params(), correctives=False)
        pts = self._points(Params())
        top, bottom = pts[self._top, 2].max(), pts[self._bottom, 2].min()
        zmax, zmin = float(out.vertices[:, 2].max()), float(out.vertices[:, 2].min())
        # signed: a landmark may sit slightly outside the surface (e.g. a head-top end site)
        return zmax - top, bottom - zmin, max(top - bottom, 1e-6)

    def measure(self, params: Params | None = None) -> Measurements:
        params = params or Params()
        p = params.resolved(self.model)
        key = skeleton_key(p.skeleton, p.skeletal_attributes)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        pts = self._points(p)
        top, bottom = float(pts[self._top, 2].max()), float(pts[self._bottom, 2].min())
        extent = top - bottom
        s = extent / self._extent0
        sole = bottom - s * self._margin_bottom
        height = extent + s * (self._margin_top + self._margin_bottom)
        span = 0.0
        width = 0.0
        if "L" in self._shoulders and "R" in self._shoulders:
            pl, pr = pts[self._shoulders["L"].upper], pts[self._shoulders["R"].upper]
            width = float(np.linalg.norm(pl - pr))
            span = width
            for side in ("L", "R"):
                path = self._arm_paths[side]
                span += float(np.linalg.norm(np.diff(pts[path], axis=0), axis=1).sum())
        legs = float(np.mean([pts[h, 2] - sole for h in self._hips])) if self._hips else 0.0
        res = Measurements(height=height, arm_span=span, leg_length=legs, shoulder_width=width)
        self._cache[key] = res
        if len(self._cache) > self.CACHE_SIZE:
            self._cache.popitem(last=False)
        return res


_MEASURERS = caches.model_cache("measurers", "a Measurer (landmarks, calibration, results) per model")


def measure(model, params: Params | None = None) -> Measurements:
    """Measurements of ``params`` on ``model`` (a :class:`Measurer` is kept per model object)."""
    m = _MEASURERS.get(model)
    if m is None:
        m = Measurer(model)
        _MEASURERS[model] = m
    return m.measure(params)
