"""Evaluating the measurement table on a body, with analytic derivatives (no bpy).

All measurements use the body in its **rest pose** with no global transform and no expression or
pose corrective, so they describe the identity (skeleton latents β^k, attribute offsets ℓ_direct,
surface shape β^s), not the current pose. In the rest pose every joint's skinning transform is a
pure scale + translation (attributes never rotate a joint), so a rest vertex is

    x_i = Σ_k w_ik (s_k (x̃_i − T⁰_k) + t_k),   x̃ = template + Σ_n β^s_n S_n

with ``t_k, s_k`` the shaped skeleton's joint positions and scales and ``T⁰`` the template joints.
That makes the measurements cheap (only the few thousand vertices they touch are evaluated, ~1 ms)
and their derivatives analytic: d x / d β^s = a_i S_n, d x / d ℓ through a forward-mode pass over
the joint tree. The solver (:mod:`.solver`) uses :meth:`Measurer.evaluate` with ``jacobian=True``.

Girths freeze the section's topology (which edges are cut, which cut points touch the tape) for
the derivative, which is exact for small changes; the value itself is always the exact section.
"""

from __future__ import annotations

import hashlib
import itertools
from collections import OrderedDict
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .. import caches
from ..kinematics import forward_kinematics
from ..naming import joint_side, name_tokens
from ..params import Params
from ..posing import arm_chains
from . import definitions as defs
from .geometry import (
    edge_faces,
    hull_contains,
    hull_perimeter,
    mesh_edges,
    plane_basis,
    plane_section,
    polygon_edges,
    section_components,
)

__all__ = ["Evaluation", "Loop", "Measurements", "Measurer", "measure", "measurer_for", "skeleton_key"]

_LN2 = float(np.log(2.0))
_UP = np.array([0.0, 0.0, 1.0])
_SEARCH_STEPS = 48
SOFT = 3e-4  # m: width of the smooth extremes (crown, soles, crotch)
BAND = 0.08  # m: girth sections consider the template edges this close to the template plane


@dataclass(frozen=True)
class Measurements:
    """Body measurements in metres (None: the model lacks the joints/landmarks to define it)."""

    height: float
    arm_span: float
    leg_length: float
    shoulder_width: float
    crotch_height: float | None = None
    inseam: float | None = None
    chest: float | None = None
    underbust: float | None = None
    waist: float | None = None
    hip: float | None = None
    thigh: float | None = None
    calf: float | None = None
    upper_arm: float | None = None
    neck: float | None = None

    def to_dict(self) -> dict[str, float]:
        """Available measurements (m), in table order (lengths, then girths)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def cm(self) -> dict[str, float]:
        return {k: 100.0 * v for k, v in self.to_dict().items()}

    def get(self, name: str) -> float | None:
        return getattr(self, name)


@dataclass
class Loop:
    """A measured girth loop for drawing: the tape polygon (convex hull corners, 3-D, in order) and
    every section point of the region, in the rest pose of the body measured."""

    name: str
    side: str
    tape: np.ndarray  # (h, 3)
    section: np.ndarray  # (m, 3)
    length: float


@dataclass
class Evaluation:
    """Values (M,) in table order of :attr:`Measurer.names`, and optionally the Jacobian (M, K + A + S)
    with respect to ``[skeleton latents, attribute offsets, shape latents]``."""

    names: tuple[str, ...]
    values: np.ndarray
    jacobian: np.ndarray | None = None
    loops: list[Loop] = field(default_factory=list)


def skeleton_key(skeleton: np.ndarray, attributes: np.ndarray, shape: np.ndarray | None = None) -> bytes:
    """Cache key of the identity parameters."""
    h = hashlib.blake2b(digest_size=16)
    for a in (skeleton, attributes, shape if shape is not None else np.zeros(0)):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(b"|")
    return h.digest()


@dataclass
class _GirthPlan:
    spec: defs.Girth
    side: str
    edges: np.ndarray  # (e, 2) subset vertex indices of the candidate edges
    faces: np.ndarray  # (e, 2) the faces beside each edge (connectivity of the cut points)
    a: int  # segment joints
    b: int
    tau: float  # axis planes: fraction along a->b
    anchor: np.ndarray  # horizontal planes: subset indices of the landmark vertex and its mirror image


@dataclass
class _Cut:
    """The part of a plane section the tape goes around."""

    points: np.ndarray  # (k, 3) kept cut points
    edges: np.ndarray  # (k, 2)
    t: np.ndarray  # (k,)
    basis: np.ndarray  # (2, 3) in-plane axes
    length: float
    hull: np.ndarray  # indices into points
    grad: np.ndarray  # (h, 2) d length / d hull corner (in-plane)
    section: np.ndarray  # (m, 3) every cut point of the region


def _cut(X, edges, faces, normal, c, center) -> _Cut | None:
    """Cut, split the cut points into loops, keep the loops whose hull encloses ``center`` (all of
    them if none does, e.g. the two thighs below the crotch), and measure their hull."""
    sec = plane_section(X, edges, normal, c)
    if len(sec) < 3:
        return None
    basis = plane_basis(normal)
    q = sec.points @ basis.T
    labels = section_components(sec.index, faces)
    qc = basis @ center
    keep = np.zeros(len(sec), dtype=bool)
    for lab in np.unique(labels):
        idx = np.nonzero(labels == lab)[0]
        if idx.size >= 3 and hull_contains(q[idx], qc):
            keep[idx] = True
    if not keep.any():
        keep[:] = True
    pts, qk = sec.points[keep], q[keep]
    length, hull, g2 = hull_perimeter(qk)
    return _Cut(pts, sec.edges[keep], sec.t[keep], basis, length, hull, g2, sec.points)


def _soft_extreme(z: np.ndarray, sign: float) -> tuple[float, np.ndarray]:
    """Smooth max (sign +1) or min (sign -1) of ``z``: log-sum-exp with width SOFT, and its
    gradient (softmax weights). Within SOFT·log(n) of the true extreme (~0.2 mm in practice)."""
    q = sign * np.asarray(z, dtype=np.float64) / SOFT
    mx = q.max()
    e = np.exp(q - mx)
    tot = e.sum()
    return float(sign * SOFT * (mx + np.log(tot))), e / tot


class Measurer:
    """The measurement table resolved on one model, with a small LRU cache of results.

    Construction (once per model, ~0.3-0.6 s on the default body) finds the joint roles, the vertex
    regions, the landmark levels on the template and the landmark vertices; :meth:`measure` then
    costs ~7 ms for all 14 measurements (cached by the identity parameters).
    """

    CACHE_SIZE = 64

    def __init__(self, model):
        self.model = model
        m = model
        J = m.num_joints
        self._J = J
        names = list(m.joint_names)
        self._roles = self._resolve_roles(names)
        # -- rest kinematics constants
        self._R0 = m.rest.rotations  # world rest rotations (attributes never rotate)
        self._T0 = m.rest.translations
        self._Tr = m.attribute_translation.reshape(J, 3, -1)
        self._Sc = m.attribute_scale
        # dominant joint of every vertex
        slot = np.argmax(m.skin_weights, axis=1)
        self._dominant = m.skin_indices[np.arange(m.num_vertices), slot]
        parts = m.metadata.get("vertex_parts", {})
        body_end = int(parts["body"][1]) if isinstance(parts.get("body"), list) else m.num_vertices
        self._body = np.zeros(m.num_vertices, dtype=bool)
        self._body[:body_end] = True
        # template rest body
        X0 = m.forward(Params(), correctives=False).vertices.astype(np.float64)
        self._X0 = X0
        polys = m.polygons
        self._sides: tuple[np.ndarray, np.ndarray] | None = None
        if polys is not None:  # the authored polygons (quads): mirror-symmetric sections
            edges, sides, pid = polygon_edges(*polys)
            self._sides = (sides, pid)
        else:
            edges = mesh_edges(m.faces)
        # ---- skeleton landmarks (arm span, shoulder width, hips)
        self._chains = {c.side: c for c in arm_chains(m)}
        self._arm_paths = {side: self._arm_path(c) for side, c in self._chains.items()}
        self._hips = [self._roles[("hip", s)] for s in ("L", "R") if ("hip", s) in self._roles]
        # ---- surface landmarks
        needed: set[int] = set()
        z = X0[:, 2]
        body_idx = np.nonzero(self._body)[0]
        zmax, zmin = float(z[body_idx].max()), float(z[body_idx].min())
        self._crown = body_idx[z[body_idx] > zmax - 0.02]
        sole = body_idx[z[body_idx] < zmin + 0.01]
        # one candidate set per foot: the sole is the mean of both feet's lowest points, which keeps
        # it (and its derivative) symmetric; a min over both feet would favour one leg
        self._soles = [sole[X0[sole, 0] >= 0], sole[X0[sole, 0] < 0]]
        self._soles = [f for f in self._soles if f.size] or [sole]
        needed.update(self._crown.tolist())
        needed.update(sole.tolist())
        self._crotch = self._find_crotch()
        needed.update(self._crotch.tolist())
        self._inseam_paths = self._find_inseam_paths()
        for path in self._inseam_paths.values():
            needed.update(path)
        # ---- girths
        neck = self._role("neck", "")
        pelvis = self._role("pelvis", "")
        self._torso_chain = self._path(pelvis, neck) + [neck] if min(neck, pelvis) >= 0 else []
        if len(self._torso_chain) < 2:
            self._torso_chain = []
        plans_global: list[tuple] = []
        anchors: dict[str, float] = {}  # template level z of resolved horizontal girths (for "between")
        anchors_x: dict[str, float] = {}  # and the x of their landmark vertex
        for g in sorted(defs.GIRTHS, key=lambda g: g.pick == "between"):  # "between" needs the others' levels
            for side in ("L", "R") if g.sided else ("",):
                got = self._plan_girth(g, side, edges, anchors, anchors_x)
                if got is None:
                    continue
                plans_global.append(got)
                needed.update(np.unique(got[2]).tolist())
                needed.update(got[7].tolist())
        # ---- the vertex subset everything is evaluated on
        sub = np.array(sorted(needed), dtype=np.int64)
        self._sub = sub
        pos = -np.ones(m.num_vertices, dtype=np.int64)
        pos[sub] = np.arange(sub.size)
        self._crown_s, self._crotch_s = pos[self._crown], pos[self._crotch]
        self._crotch_point_s = int(pos[self._crotch[np.argmin(X0[self._crotch, 2])]]) if self._crotch.size else -1
        self._soles_s = [pos[f] for f in self._soles]
        self._inseam_s = {s: pos[np.array(p)] for s, p in self._inseam_paths.items()}
        self._girths = [
            _GirthPlan(g, side, pos[e], ef, a, b, tau, pos[anc]) for (g, side, e, ef, a, b, tau, anc) in plans_global
        ]
        self._template_sub = m.template[sub].astype(np.float64)
        self._shape_sub = m.shape_basis[:, sub].astype(np.float64)  # (S, n, 3)
        self._shape_flat = np.ascontiguousarray(self._shape_sub.reshape(self._shape_sub.shape[0], -1))
        self._skin_idx = m.skin_indices[sub]
        self._skin_w = m.skin_weights[sub].astype(np.float64)
        # ---- measurement names available on this model
        names_avail: list[str] = ["height", "arm_span", "leg_length", "shoulder_width"]
        if self._crotch.size:
            names_avail.append("crotch_height")
        if len(self._inseam_paths) and self._crotch.size:
            names_avail.append("inseam")
        have = {p.spec.name for p in self._girths}
        names_avail += [g.name for g in defs.GIRTHS if g.name in have]
        self.names: tuple[str, ...] = tuple(names_avail)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._cache: OrderedDict[bytes, Measurements] = OrderedDict()

    # ------------------------------------------------------------------ roles and regions
    def _resolve_roles(self, names: list[str]) -> dict[tuple[str, str], int]:
        out: dict[tuple[str, str], int] = {}
        for role, spec in defs.ROLES.items():
            for side in ("L", "R") if spec.sided else ("",):
                for j, n in enumerate(names):
                    t = set(name_tokens(n))
                    if joint_side(n) != side or not t & set(spec.words) or t & set(spec.exclude):
                        continue
                    out[(role, side)] = j
                    break
        return out

    def _role(self, role: str, side: str) -> int:
        spec = defs.ROLES[role]
        return self._roles.get((role, side if spec.sided else ""), -1)

    def _path(self, a: int, b: int) -> list[int]:
        """Joints from a (included) down the chain to b (excluded); [] if b does not descend from a."""
        par = self.model.joint_parents
        chain = []
        j = int(par[b]) if b >= 0 else -1
        while j >= 0 and j != a:
            chain.append(j)
            j = int(par[j])
        if j != a:
            return []
        return [a, *chain[::-1]]

    def _subtree(self, j: int) -> set[int]:
        par = self.model.joint_parents
        out = {j}
        for k in range(j + 1, self._J):  # parents precede children
            if int(par[k]) in out:
                out.add(k)
        return out

    def _region_joints(self, region: str, side: str) -> set[int]:
        spec = defs.REGIONS[region]
        if spec[0] == "except":
            out = set(range(self._J))
            roots = {"arms": ("shoulder", ("L", "R")), "head": ("head", ("",)), "lower_legs": ("knee", ("L", "R"))}
            for name in spec[1:]:
                role, sides = roots[name]
                for s in sides:
                    j = self._role(role, s)
                    if j < 0:
                        return set()
                    out -= self._subtree(j)
            return out
        if spec[0] == "path":
            a, b = self._role(spec[1], side), self._role(spec[2], side)
            return set(self._path(a, b)) if a >= 0 and b >= 0 else set()
        raise ValueError(f"unknown region rule {spec!r}")

    def _region_mask(self, joints: set[int]) -> np.ndarray:
        """Body vertices whose dominant joint is in ``joints``, made mirror-consistent (a vertex is
        in the region if it or its mirror image is in the mirrored region): a tie between two
        equal skin weights must not make the left and right regions differ."""
        js = np.fromiter(joints, dtype=np.int64)
        mask = np.isin(self._dominant, js) & self._body
        mir = self.model.mirror()
        if mir is not None:
            vm, jm, _ = mir
            mask |= (np.isin(self._dominant, jm[js]) & self._body)[vm]
        return mask

    # ------------------------------------------------------------------ landmarks on the template
    def _medial_sign(self, side: str) -> float:
        hip = self._role("hip", side)
        return -1.0 if hip >= 0 and self._T0[hip, 0] > 0 else 1.0  # towards the midline

    def _find_crotch(self) -> np.ndarray:
        """Midline vertices of the torso at the crotch (the lowest midline point between the legs)."""
        m = self.model
        torso = self._region_joints("torso", "")
        hl, hr = self._role("hip", "L"), self._role("hip", "R")
        kl = self._role("knee", "L")
        if not torso or min(hl, hr, kl) < 0:
            return np.zeros(0, dtype=np.int64)
        X0 = self._X0
        mir = m.mirror()
        if mir is not None:
            midline = mir[0] == np.arange(m.num_vertices)
        else:
            midline = np.abs(X0[:, 0]) < 2e-3
        region = self._region_mask(torso | set(self._path(hl, kl)) | set(self._path(hr, self._role("knee", "R"))))
        zk, zh = self._T0[kl, 2], self._T0[hl, 2]
        cand = np.nonzero(midline & region & (X0[:, 2] > zk) & (X0[:, 2] < zh + 0.05))[0]
        if cand.size == 0:
            return cand
        lowest = cand[np.argmin(X0[cand, 2])]
        near = cand[(X0[cand, 2] < X0[lowest, 2] + 0.02) & (np.abs(X0[cand, 1] - X0[lowest, 1]) < 0.05)]
        return np.unique(near)

    def _find_inseam_paths(self) -> dict[str, list[int]]:
        """Per leg: landmark vertices down the inside of the leg (medial-most points of sections
        perpendicular to the thigh and shin), ending at the inner ankle."""
        out: dict[str, list[int]] = {}
        X0 = self._X0
        for side in ("L", "R"):
            hip, knee, ankle = (self._role(r, side) for r in ("hip", "knee", "ankle"))
            if min(hip, knee, ankle) < 0 or not self._crotch.size:
                continue
            sign = self._medial_sign(side)
            thigh = self._region_mask(set(self._path(hip, knee)))
            shin = self._region_mask(set(self._path(knee, ankle)) | {ankle})
            path: list[int] = []
            for a, b, mask, ts in (
                (hip, knee, thigh, (0.2, 0.4, 0.6, 0.8)),
                (knee, ankle, shin, (0.0, 0.25, 0.5, 0.75, 1.0)),
            ):
                A, B = self._T0[a], self._T0[b]
                n = (B - A) / np.linalg.norm(B - A)
                for t in ts:
                    c = float(n @ (A + t * (B - A)))
                    d = np.abs(X0 @ n - c)
                    cand = np.nonzero(mask & (d < 0.01))[0]
                    if cand.size == 0:
                        continue
                    path.append(int(cand[np.argmax(sign * X0[cand, 0])]))
            if len(path) >= 3:
                out[side] = path
        return out

    def _torso_center(self, pts: np.ndarray, z: float) -> np.ndarray:
        """The torso axis (the joint chain from the pelvis up to the neck) at height ``z``."""
        chain = self._torso_chain
        p = pts[chain]
        zs = p[:, 2]
        if z <= zs[0]:
            return np.array([p[0, 0], p[0, 1], z])
        for k in range(len(chain) - 1):
            if zs[k] <= z <= zs[k + 1] and zs[k + 1] > zs[k]:
                f = (z - zs[k]) / (zs[k + 1] - zs[k])
                q = p[k] + f * (p[k + 1] - p[k])
                return np.array([q[0], q[1], z])
        return np.array([p[-1, 0], p[-1, 1], z])

    def _plan_girth(self, g: defs.Girth, side: str, edges: np.ndarray, anchors: dict[str, float], anchors_x):
        joints = self._region_joints(g.region, side)
        a, b = self._role(g.axis[0], side), self._role(g.axis[1], side)
        if not joints or a < 0 or b < 0 or (g.normal == "up" and not self._torso_chain):
            return None
        mask = self._region_mask(joints)
        e = edges[mask[edges[:, 0]] | mask[edges[:, 1]]]  # edges touching the region (complete borders)
        if e.shape[0] < 3:
            return None
        ef = edge_faces(self.model.faces, e, self._sides)
        X0 = self._X0
        A, B = self._T0[a], self._T0[b]
        if g.normal == "axis":
            n = (B - A) / np.linalg.norm(B - A)

            def girth_at(t: float) -> float:
                o = A + t * (B - A)
                cut = _cut(X0, e, ef, n, float(n @ o), o)
                return cut.length if cut is not None else 0.0

            tau = self._pick_level(g, girth_at)
            if tau is None:
                return None
            keep = self._band(e, n, float(n @ (A + tau * (B - A))))
            return g, side, e[keep], ef[keep], a, b, tau, np.zeros(0, dtype=np.int64)
        # horizontal plane through a landmark vertex
        za, zb = A[2], B[2]

        def level(t: float) -> float:
            return float(za + t * (zb - za))

        def girth_z(zz: float) -> float:
            cut = _cut(X0, e, ef, _UP, zz, self._torso_center(self._T0, zz))
            return cut.length if cut is not None else 0.0

        lo, hi = level(g.search[0]), level(g.search[1])
        verts = np.nonzero(mask)[0]
        if g.pick == "front":
            band = verts[(X0[verts, 2] > lo) & (X0[verts, 2] < hi) & (np.abs(X0[verts, 0]) > 0.02)]
            if band.size == 0:
                return None
            near = band[[int(np.argmin(X0[band, 1]))]]
            zz = float(X0[near[0], 2])
        elif g.pick == "between":
            ga, gb, f = g.between
            if ga not in anchors or gb not in anchors:
                return None
            zz = anchors[ga] + f * (anchors[gb] - anchors[ga])
        else:
            tz = self._pick_level(g, lambda t: girth_z(level(t)))
            if tz is None:
                return None
            zz = level(tz)
        if g.pick != "front":
            near = verts[np.abs(X0[verts, 2] - zz) < 0.006]
            if near.size == 0:
                return None
        if g.anchor == "front":
            if g.pick == "between":  # stay in the column of the first girth's landmark (the bust point)
                x_ref = abs(anchors_x.get(g.between[0], 0.0))
                col = near[np.abs(np.abs(X0[near, 0]) - x_ref) < 0.02]
                near = col if col.size else near
            anchor = int(near[np.argmin(X0[near, 1])])
        elif g.anchor == "back":
            anchor = int(near[np.argmax(X0[near, 1])])
        else:
            anchor = int(near[np.argmax(np.abs(X0[near, 0]))])
        anchors[g.name] = float(X0[anchor, 2])
        anchors_x[g.name] = float(X0[anchor, 0])
        keep = self._band(e, _UP, float(X0[anchor, 2]))
        mir = self.model.mirror()
        pair = [anchor]
        if mir is not None and int(mir[0][anchor]) != anchor:
            pair.append(int(mir[0][anchor]))  # the plane passes through the mean level of both sides
        return g, side, e[keep], ef[keep], a, b, 0.0, np.array(pair, dtype=np.int64)

    def _band(self, e: np.ndarray, normal: np.ndarray, c: float) -> np.ndarray:
        """Mask of the edges of ``e`` within :data:`BAND` of the template plane: the plane follows a landmark
        of the mesh or the skeleton, so on any identity it cuts the mesh near where it cuts the
        template; far edges are never crossed and are skipped (5x faster sections)."""
        d = self._X0 @ normal - c
        da, db = d[e[:, 0]], d[e[:, 1]]
        return (np.minimum(da, db) < BAND) & (np.maximum(da, db) > -BAND)

    @staticmethod
    def _pick_level(g: defs.Girth, girth_at) -> float | None:
        lo, hi = g.search
        if g.pick == "at":
            return 0.5 * (lo + hi)
        ts = np.linspace(lo, hi, _SEARCH_STEPS)
        vals = np.array([girth_at(float(t)) for t in ts])
        ok = vals > 0
        if not ok.any():
            return None
        vals = np.where(ok, vals, np.inf if g.pick == "min" else -np.inf)
        k = int(np.argmin(vals) if g.pick == "min" else np.argmax(vals))
        # parabolic refinement between the neighbours (the level of the extremum, not the grid point)
        if 0 < k < ts.size - 1 and ok[k - 1] and ok[k + 1]:
            y0, y1, y2 = vals[k - 1], vals[k], vals[k + 1]
            den = y0 - 2 * y1 + y2
            if abs(den) > 1e-12:
                return float(ts[k] + 0.5 * (y0 - y2) / den * (ts[1] - ts[0]))
        return float(ts[k])

    def _arm_path(self, chain) -> list[int]:
        """Point indices (joints, J + end site) from the shoulder to the fingertip."""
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
        m = self.model
        J = m.num_joints
        pts = self._T0
        if m.end_site_parents.size:
            pts = np.concatenate([pts, m.end_site_positions(m.rest)])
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

    # ------------------------------------------------------------------ evaluation
    def _identity(self, params: Params | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = (params or Params()).resolved(self.model)
        return p.skeleton, p.skeletal_attributes, p.shape

    def _skeleton(self, ell: np.ndarray, jacobian: bool):
        """Rest-pose joint positions t (J, 3), scales s (J,), end sites (Y, 3); with ``jacobian``
        also dt/dℓ (J, 3, A), ds/dℓ (J, A) and d end sites / dℓ (Y, 3, A)."""
        m = self.model
        dt, log2s = m.local_skeleton(ell)
        tloc = m.joint_offsets + dt
        sloc = np.exp2(log2s)
        st = forward_kinematics(m.joint_parents, tloc, m.prerotation_matrices, sloc, levels=m._levels)
        t, s = st.translations, st.scales
        sites = m.end_site_positions(st) if m.end_site_parents.size else np.zeros((0, 3))
        if not jacobian:
            return t, s, sites, None, None, None
        J, A = self._J, ell.size
        dT = np.zeros((J, 3, A))
        dS = np.zeros((J, A))
        par = m.joint_parents
        R0 = self._R0
        for j in range(J):
            p = int(par[j])
            if p < 0:
                dS[j] = s[j] * _LN2 * self._Sc[j]
                dT[j] = self._Tr[j]
                continue
            dS[j] = dS[p] * sloc[j] + s[j] * _LN2 * self._Sc[j]
            dT[j] = dT[p] + np.outer(R0[p] @ tloc[j], dS[p]) + s[p] * (R0[p] @ self._Tr[j])
        dSites = np.zeros((sites.shape[0], 3, A))
        for k, p in enumerate(m.end_site_parents):
            p = int(p)
            dSites[k] = dT[p] + np.outer(R0[p] @ m.end_site_offsets[k], dS[p])
        return t, s, sites, dT, dS, dSites

    def _vertices(self, t: np.ndarray, s: np.ndarray, shape: np.ndarray):
        """Rest vertices of the subset (n, 3), their shaped template x̃ (n, 3) and scale a (n,)."""
        xt = self._template_sub
        if shape.size and shape.any():
            xt = xt + (shape @ self._shape_flat).reshape(-1, 3)
        a = (self._skin_w * s[self._skin_idx]).sum(axis=1)
        u = t - s[:, None] * self._T0  # (J, 3): translation part of each joint's rest skinning transform
        b = np.einsum("ni,nic->nc", self._skin_w, u[self._skin_idx])
        return a[:, None] * xt + b, xt, a

    def evaluate(
        self, params: Params | None = None, jacobian: bool = False, loops: bool = False, only=None
    ) -> Evaluation:
        """All available measurements (m) of an identity; ``jacobian`` adds d values / d
        ``[skeleton latents (K), attribute offsets (A), shape latents (S)]``; ``loops`` adds the
        girth loops for drawing. ``only``: names to compute (the other girths are skipped and
        read 0; the solver asks only for what a stage needs)."""
        beta_k, ell_d, beta_s = self._identity(params)
        m = self.model
        ell = m.skeleton_mean + beta_k @ m.skeleton_basis + ell_d
        t, s, sites, dT, dS, dSites = self._skeleton(ell, jacobian)
        X, xt, a = self._vertices(t, s, beta_s)
        M = len(self.names)
        n = X.shape[0]
        vals = np.zeros(M)
        Gv = np.zeros((M, n, 3)) if jacobian else None  # d value / d subset vertex
        Gp = np.zeros((M, self._J + sites.shape[0], 3)) if jacobian else None  # d value / d joint or end site
        pts = np.concatenate([t, sites]) if sites.size else t
        # --- sole / crown
        # smooth extremes (log-sum-exp over the candidate vertices, SOFT m wide): the lowest sole
        # point of each foot and the crown switch between vertices as the body changes; a hard
        # min/max would put kinks into the solver's objective
        soles = [_soft_extreme(X[f, 2], -1.0) for f in self._soles_s]
        sole = float(np.mean([v for v, _ in soles]))
        crown, crown_w = _soft_extreme(X[self._crown_s, 2], 1.0)

        def add_v(row: int, v: int, g) -> None:
            if Gv is not None:
                Gv[row, v] += g

        def add_p(row: int, p: int, g) -> None:
            if Gp is not None:
                Gp[row, p] += g

        def add_vs(row: int, vs: np.ndarray, w: np.ndarray) -> None:  # z-gradient on several vertices
            if Gv is not None:
                np.add.at(Gv[row, :, 2], vs, w)

        def add_sole(row: int, weight: float) -> None:  # d value / d sole = -weight
            for f, (_, wf) in zip(self._soles_s, soles):
                add_vs(row, f, -weight * wf / len(soles))

        r = self._index
        vals[r["height"]] = crown - sole
        add_vs(r["height"], self._crown_s, crown_w)
        add_sole(r["height"], 1.0)
        # --- skeleton lengths
        if "L" in self._chains and "R" in self._chains:
            ul, ur = self._chains["L"].upper, self._chains["R"].upper
            d = pts[ul] - pts[ur]
            w = float(np.linalg.norm(d))
            vals[r["shoulder_width"]] = w
            u = d / max(w, 1e-12)
            add_p(r["shoulder_width"], ul, u)
            add_p(r["shoulder_width"], ur, -u)
            span = w
            add_p(r["arm_span"], ul, u)
            add_p(r["arm_span"], ur, -u)
            for side in ("L", "R"):
                path = self._arm_paths[side]
                for i0, i1 in itertools.pairwise(path):
                    seg = pts[i1] - pts[i0]
                    ln = float(np.linalg.norm(seg))
                    span += ln
                    us = seg / max(ln, 1e-12)
                    add_p(r["arm_span"], i1, us)
                    add_p(r["arm_span"], i0, -us)
            vals[r["arm_span"]] = span
        if self._hips:
            vals[r["leg_length"]] = float(np.mean([pts[h, 2] for h in self._hips])) - sole
            for h in self._hips:
                add_p(r["leg_length"], h, _UP / len(self._hips))
            add_sole(r["leg_length"], 1.0)
        # --- crotch and inseam
        if "crotch_height" in r:
            crotch, crotch_w = _soft_extreme(X[self._crotch_s, 2], -1.0)
            vals[r["crotch_height"]] = crotch - sole
            add_vs(r["crotch_height"], self._crotch_s, crotch_w)
            crotch_v = self._crotch_point_s  # the inseam starts at the template's crotch point
            add_sole(r["crotch_height"], 1.0)
            if "inseam" in r:
                row = r["inseam"]
                sides = list(self._inseam_s)
                total = 0.0
                for side in sides:
                    path = [crotch_v, *self._inseam_s[side].tolist()]
                    wgt = 1.0 / len(sides)
                    for i0, i1 in itertools.pairwise(path):
                        seg = X[i1] - X[i0]
                        ln = float(np.linalg.norm(seg))
                        total += wgt * ln
                        us = seg / max(ln, 1e-12)
                        add_v(row, i1, wgt * us)
                        add_v(row, i0, -wgt * us)
                    total += wgt * (X[path[-1], 2] - sole)
                    add_v(row, path[-1], wgt * _UP)
                    add_sole(row, wgt)
                vals[row] = total
        # --- girths
        out_loops: list[Loop] = []
        counts: dict[str, int] = {}
        for gp in self._girths:
            counts[gp.spec.name] = counts.get(gp.spec.name, 0) + 1
        for gp in self._girths:
            if only is not None and gp.spec.name not in only:
                continue
            row = r[gp.spec.name]
            wgt = 1.0 / counts[gp.spec.name]
            if gp.spec.normal == "axis":
                A, B = pts[gp.a], pts[gp.b]
                nrm = (B - A) / np.linalg.norm(B - A)
                center = A + gp.tau * (B - A)
                c = float(nrm @ center)
            else:
                nrm = _UP
                c = float(X[gp.anchor, 2].mean())
                center = self._torso_center(pts, c)
            cut = _cut(X, gp.edges, gp.faces, nrm, c, center)
            if cut is None:
                continue
            vals[row] += wgt * cut.length
            if loops:
                out_loops.append(Loop(gp.spec.name, gp.side, cut.points[cut.hull], cut.section, cut.length))
            if Gv is None:
                continue
            g3 = cut.grad @ cut.basis  # (h, 3) in-plane gradient at the hull corners
            e = cut.edges[cut.hull]
            tt = cut.t[cut.hull]
            d = X[e[:, 1]] - X[e[:, 0]]
            nd = d @ nrm
            nd = np.where(np.abs(nd) < 1e-9, np.copysign(1e-9, nd), nd)
            slide = g3 - ((g3 * d).sum(axis=1) / nd)[:, None] * nrm[None, :]
            np.add.at(Gv[row], e[:, 0], wgt * (1.0 - tt)[:, None] * slide)
            np.add.at(Gv[row], e[:, 1], wgt * tt[:, None] * slide)
            dc = wgt * float(((g3 * d).sum(axis=1) / nd).sum())  # d length / d plane offset
            if gp.spec.normal == "axis":
                add_p(row, gp.a, (1.0 - gp.tau) * dc * nrm)
                add_p(row, gp.b, gp.tau * dc * nrm)
            else:
                for v in gp.anchor:
                    add_v(row, int(v), dc * _UP / gp.anchor.size)
        ev = Evaluation(self.names, vals, loops=out_loops)
        if jacobian:
            ev.jacobian = self._chain(Gv, Gp, xt, a, dT, dS, dSites)
        return ev

    def _chain(self, Gv, Gp, xt, a, dT, dS, dSites) -> np.ndarray:
        """Jacobian (M, K + A + S) from the gradients with respect to subset vertices and points."""
        m = self.model
        M = Gv.shape[0]
        touched = np.nonzero(np.any(Gv != 0.0, axis=(0, 2)))[0]
        q = touched.size
        g = Gv[:, touched]  # (M, q, 3)
        # shape: d x_i / d β^s_n = a_i S_n(i)
        Sg = self._shape_flat.reshape(self._shape_flat.shape[0], -1, 3)[:, touched].reshape(-1, 3 * q)
        ga = (g * a[touched][None, :, None]).reshape(M, 3 * q)
        d_shape = ga @ Sg.T if Sg.shape[0] else np.zeros((M, 0))
        # attributes through the skin: d x_i = x̃_i (Σ_k w_ik ds_k) + Σ_k w_ik (dt_k − T⁰_k ds_k),
        # contracted with the vertex gradients first so everything is a small matrix product
        W = np.zeros((q, self._J))
        np.add.at(
            W,
            (np.repeat(np.arange(q), self._skin_idx.shape[1]), self._skin_idx[touched].reshape(-1)),
            self._skin_w[touched].reshape(-1),
        )
        gx = np.einsum("mqc,qc->mq", g, xt[touched])  # (M, q)
        d_attr = (gx @ W) @ dS  # (M, A)
        lin = dT - self._T0[:, :, None] * dS[:, None, :]  # (J, 3, A)
        Gk = g.transpose(0, 2, 1) @ W  # (M, 3, J)
        d_attr += Gk.transpose(0, 2, 1).reshape(M, -1) @ lin.reshape(-1, lin.shape[2])
        A = dS.shape[1]
        dP = np.concatenate([dT, dSites]) if dSites.size else dT  # (P, 3, A)
        d_attr += np.einsum("mpc,pca->ma", Gp, dP)
        d_lat = d_attr @ m.skeleton_basis.T if m.num_skeleton else np.zeros((M, 0))
        assert d_attr.shape[1] == A
        return np.concatenate([d_lat, d_attr, d_shape], axis=1)

    def measure(self, params: Params | None = None) -> Measurements:
        """All measurements (m) of an identity, cached by its parameters."""
        beta_k, ell_d, beta_s = self._identity(params)
        key = skeleton_key(beta_k, ell_d, beta_s)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        ev = self.evaluate(Params(skeleton=beta_k, skeletal_attributes=ell_d, shape=beta_s))
        kw: dict[str, Any] = {n: float(v) for n, v in zip(ev.names, ev.values)}
        res = Measurements(**kw)
        self._cache[key] = res
        if len(self._cache) > self.CACHE_SIZE:
            self._cache.popitem(last=False)
        return res

    def loops(self, params: Params | None = None) -> list[Loop]:
        """The girth loops of an identity (rest pose) for drawing."""
        return self.evaluate(params, loops=True).loops


_MEASURERS = caches.model_cache("measurers", "a Measurer (landmarks, levels, cached results) per model")


def measurer_for(model) -> Measurer:
    """The :class:`Measurer` of a model object (built once and kept, registry cache ``measurers``)."""
    m = _MEASURERS.get(model)
    if m is None:
        m = Measurer(model)
        _MEASURERS[model] = m
    return m


def measure(model, params: Params | None = None) -> Measurements:
    """Measurements of ``params`` on ``model`` (a :class:`Measurer` is kept per model object)."""
    return measurer_for(model).measure(params)
