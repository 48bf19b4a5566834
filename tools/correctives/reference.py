"""Reference deformation the correctives are trained against (build time only, numpy).

``reference = DeltaMush(DQS(rest))``:

1. **Dual-quaternion skinning** (Kavan et al. 2007; Blender's Armature "Preserve Volume") of the
   rest surface with the model's own skin weights: no candy-wrapper collapse under twist and far
   less volume loss in bends than LBS, but DQS bulges at the outside of a bend and keeps LBS's
   sharp inner crease.
2. **Rest-relative smoothing** (delta mush, Mancewicz et al. 2014; Blender's Corrective Smooth
   "Only Smooth" with rest-space deltas): the rest surface is Laplacian-smoothed and its detail
   ``d_i = F̄_i^T (x̄_i - S(x̄)_i)`` stored in per-vertex tangent frames of the smoothed rest; the
   posed surface is smoothed with the same operator and the detail re-applied in the posed smooth
   frames, ``x_i = S(x)_i + F_i d_i``. Rigidly moving parts are reproduced exactly (smoothing and
   frames commute with rigid motion), so the reference only differs from LBS near joints.
3. **Volume restoration** at limb joints: each bent joint's region is inflated along the normals
   (smooth bump, capped) so its closed volume matches the rest volume (:func:`restore_volume`).
   Trunk, neck and head joints are skipped: their regions are open patches of a large surface,
   not solids, so a fan-closed volume is not meaningful there.

The class caches everything that only depends on the rest surface, so evaluating one pose costs a
few tens of milliseconds on a 13k-vertex body.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from atlas_addon.core.model import Model
from atlas_addon.core.params import Params
from atlas_addon.core.skinning import skin_matrices

from .mesh import Adjacency, ClosedPatch, adjacency, boundary_loops, smooth, tangent_frames, vertex_normals

__all__ = ["ReferenceDeformer", "ReferenceSettings", "dqs", "matrices_to_quats", "quat_mul"]


def matrices_to_quats(r: np.ndarray) -> np.ndarray:
    """Vectorised rotation matrices ``(N, 3, 3)`` -> unit quaternions ``(N, 4)`` xyzw (Shepperd)."""
    r = np.asarray(r, dtype=np.float64)
    n = r.shape[0]
    q = np.empty((n, 4))
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    diag = np.stack([r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]], axis=1)
    case = np.where(tr > diag.max(axis=1), 3, diag.argmax(axis=1))
    for c in range(4):
        m = case == c
        if not m.any():
            continue
        rr = r[m]
        if c == 3:
            s = np.sqrt(np.maximum(1.0 + tr[m], 1e-30)) * 2
            q[m] = np.stack(
                [
                    (rr[:, 2, 1] - rr[:, 1, 2]) / s,
                    (rr[:, 0, 2] - rr[:, 2, 0]) / s,
                    (rr[:, 1, 0] - rr[:, 0, 1]) / s,
                    0.25 * s,
                ],
                axis=1,
            )
        elif c == 0:
            s = np.sqrt(np.maximum(1.0 + rr[:, 0, 0] - rr[:, 1, 1] - rr[:, 2, 2], 1e-30)) * 2
            q[m] = np.stack(
                [
                    0.25 * s,
                    (rr[:, 0, 1] + rr[:, 1, 0]) / s,
                    (rr[:, 0, 2] + rr[:, 2, 0]) / s,
                    (rr[:, 2, 1] - rr[:, 1, 2]) / s,
                ],
                axis=1,
            )
        elif c == 1:
            s = np.sqrt(np.maximum(1.0 + rr[:, 1, 1] - rr[:, 0, 0] - rr[:, 2, 2], 1e-30)) * 2
            q[m] = np.stack(
                [
                    (rr[:, 0, 1] + rr[:, 1, 0]) / s,
                    0.25 * s,
                    (rr[:, 1, 2] + rr[:, 2, 1]) / s,
                    (rr[:, 0, 2] - rr[:, 2, 0]) / s,
                ],
                axis=1,
            )
        else:
            s = np.sqrt(np.maximum(1.0 + rr[:, 2, 2] - rr[:, 0, 0] - rr[:, 1, 1], 1e-30)) * 2
            q[m] = np.stack(
                [
                    (rr[:, 0, 2] + rr[:, 2, 0]) / s,
                    (rr[:, 1, 2] + rr[:, 2, 1]) / s,
                    0.25 * s,
                    (rr[:, 1, 0] - rr[:, 0, 1]) / s,
                ],
                axis=1,
            )
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of xyzw quaternions (broadcasting)."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (N, 3) by unit quaternions ``q`` (N, 4) xyzw."""
    u, w = q[:, :3], q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def dqs(rest: np.ndarray, skin: np.ndarray, indices: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Dual-quaternion skinning of ``rest`` (V, 3) with ``skin`` (J, 3, 4) ``[sR|t]`` transforms.

    Uniform joint scales are blended linearly and applied before the rigid part. Quaternions are
    sign-aligned to each vertex's strongest influence (antipodality fix).
    """
    m = np.asarray(skin, dtype=np.float64)
    lin = m[:, :, :3]
    s = np.cbrt(np.linalg.det(lin))
    rot = lin / s[:, None, None]
    qr = matrices_to_quats(rot)
    t = np.concatenate([m[:, :, 3], np.zeros((m.shape[0], 1))], axis=1)
    qd = 0.5 * quat_mul(t, qr)
    idx = np.asarray(indices, dtype=np.int64)
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum(axis=1, keepdims=True)
    main = idx[np.arange(idx.shape[0]), np.argmax(w, axis=1)]
    sign = np.sign(np.einsum("vkc,vc->vk", qr[idx], qr[main]))
    sign[sign == 0] = 1.0
    ws = w * sign
    br = np.einsum("vk,vkc->vc", ws, qr[idx])
    bd = np.einsum("vk,vkc->vc", ws, qd[idx])
    sc = np.einsum("vk,vk->v", w, s[idx])
    norm = np.linalg.norm(br, axis=1, keepdims=True)
    br /= norm
    bd /= norm
    conj = br * np.array([-1.0, -1.0, -1.0, 1.0])
    trans = 2.0 * quat_mul(bd, conj)[:, :3]
    return _rotate(br, sc[:, None] * np.asarray(rest, dtype=np.float64)) + trans


def _vertex_areas(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    fa = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) / 3.0
    return np.bincount(faces.reshape(-1), weights=np.repeat(fa, 3), minlength=x.shape[0])


def _vertex_areas_local(xl: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = xl[faces[:, 0]], xl[faces[:, 1]], xl[faces[:, 2]]
    fa = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) / 3.0
    return np.bincount(faces.reshape(-1), weights=np.repeat(fa, 3), minlength=xl.shape[0])


@dataclass
class VolumeRegion:
    joint: int
    vertices: np.ndarray  # = patch.vertices
    psi: np.ndarray
    patch: ClosedPatch
    rest_volume: float
    max_offset: float


@dataclass
class ReferenceSettings:
    """Settings of the reference deformation (recorded in the model metadata)."""

    method: str = "dqs+deltamush"  # "lbs", "dqs", "lbs+deltamush", "dqs+deltamush"
    smooth_iterations: int = 12
    smooth_step: float = 0.5
    restore_volume: bool = True
    max_inflation: float = 0.3  # largest normal offset of the restoration, x the seam-ring radius
    volume_limbs_only: bool = True  # restore volume at lateral (limb) joints only

    def to_dict(self) -> dict:
        return {
            k: getattr(self, k)
            for k in (
                "method",
                "smooth_iterations",
                "smooth_step",
                "restore_volume",
                "max_inflation",
                "volume_limbs_only",
            )
        }

    @classmethod
    def from_dict(cls, d: dict) -> ReferenceSettings:
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


@dataclass
class ReferenceDeformer:
    """Evaluates LBS and the reference deformation of one model/identity for many poses."""

    model: Model
    settings: ReferenceSettings = field(default_factory=ReferenceSettings)
    identity: Params = field(default_factory=Params)
    damping: float = 1e-3

    def __post_init__(self) -> None:
        m = self.model
        self.rest, _ = m.rest_surface(self.identity.resolved(m), correctives=False)
        self.rest = np.asarray(self.rest, dtype=np.float64)
        self.faces = np.asarray(m.faces, dtype=np.int64)
        self.adj: Adjacency = adjacency(self.faces, m.num_vertices)
        s = self.settings
        self.rest_smooth = smooth(self.rest, self.adj, s.smooth_iterations, s.smooth_step)
        frames = tangent_frames(self.rest_smooth, self.faces, self.adj)
        self.rest_detail = np.einsum("vji,vj->vi", frames, self.rest - self.rest_smooth)
        self.rest_normals = vertex_normals(self.rest, self.faces)
        self.volume_regions: list[VolumeRegion] = self._volume_regions() if s.restore_volume else []

    # ------------------------------------------------------------------
    def params(self, pose: np.ndarray) -> Params:
        p = self.identity.resolved(self.model)
        p.pose = np.asarray(pose, dtype=np.float64).reshape(self.model.num_joints, 3).copy()
        p.global_rotation = np.zeros(3)
        p.global_translation = np.zeros(3)
        return p

    def skin_transforms(self, pose: np.ndarray) -> np.ndarray:
        """``(J, 3, 4)`` skinning transforms ``G_j IB_j`` of a pose (identity fixed)."""
        state = self.model.skeleton(self.params(pose))
        return skin_matrices(state.matrices, self.model.inverse_bind)

    def blended(self, skin: np.ndarray) -> np.ndarray:
        """Per-vertex blended LBS transform ``(V, 3, 4)`` (float64)."""
        m = self.model
        a = skin.reshape(skin.shape[0], 12)
        w = np.asarray(m.skin_weights, dtype=np.float64)
        return np.einsum("vk,vkc->vc", w, a[m.skin_indices]).reshape(-1, 3, 4)

    def lbs(self, pose: np.ndarray, skin: np.ndarray | None = None, rest: np.ndarray | None = None) -> np.ndarray:
        skin = self.skin_transforms(pose) if skin is None else skin
        b = self.blended(skin)
        x = self.rest if rest is None else rest
        return np.einsum("vij,vj->vi", b[:, :, :3], x) + b[:, :, 3]

    def reference(self, pose: np.ndarray, skin: np.ndarray | None = None) -> np.ndarray:
        """The reference posed surface ``(V, 3)`` float64."""
        s = self.settings
        skin = self.skin_transforms(pose) if skin is None else skin
        base = s.method.split("+")[0]
        if base == "dqs":
            x = dqs(self.rest, skin, self.model.skin_indices, self.model.skin_weights)
        else:
            x = self.lbs(pose, skin)
        if s.method.endswith("deltamush"):
            sm = smooth(x, self.adj, s.smooth_iterations, s.smooth_step)
            frames = tangent_frames(sm, self.faces, self.adj)
            x = sm + np.einsum("vij,vj->vi", frames, self.rest_detail)
        if self.volume_regions:
            x = self.restore_volume(x, pose)
        return x

    # ------------------------------------------------------------------ volume restoration
    def _volume_regions(self) -> list[VolumeRegion]:
        from .regions import default_excluded_joints, dense_skin, joint_region, side_of_joints, subtree

        m = self.model
        dense = dense_skin(m)
        excl = set(default_excluded_joints(m))
        side = side_of_joints(m)
        out = []
        for j in range(m.num_joints):
            if j in excl or dense[:, subtree(m.joint_parents, j)].sum() == 0:
                continue
            if self.settings.volume_limbs_only and side[j] == 0 and (side != 0).any():
                continue  # trunk/neck/head patches are not solids: their fan-closed volume is meaningless
            reg = joint_region(m, self.adj, self.rest, dense, j, [j])
            ring_r = float(np.linalg.norm(self.rest[reg.ring] - m.rest.translations[j], axis=1).mean())
            r = float(np.clip(1.5 * ring_r, 0.02, 0.12))
            sel = reg.segment & (reg.geodesic < r)
            faces = self.faces[np.all(sel[self.faces], axis=1)]
            if faces.shape[0] < 8:
                continue
            patch = ClosedPatch(faces, boundary_loops(faces))
            v0 = patch.volume(self.rest)
            verts = patch.vertices
            area = _vertex_areas(self.rest, faces)[verts]
            if v0 <= 0.1 * area.sum() * ring_r:  # a thin sheet, not a solid: volume is meaningless
                continue
            psi = (1.0 - reg.geodesic[verts] / r) ** 2
            out.append(VolumeRegion(j, verts, psi, patch, v0, self.settings.max_inflation * ring_r))
        return out

    def restore_volume(self, x: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Inflate/deflate each bent joint's region along the normals (smooth bump peaking at
        the seam ring, zero at the region border) so its closed volume equals the rest volume."""
        pose = np.asarray(pose, dtype=np.float64).reshape(-1, 3)
        active = [vr for vr in self.volume_regions if np.any(pose[vr.joint] != 0.0)]
        if not active:
            return x
        x = x.copy()
        normals = vertex_normals(x, self.faces)
        for vr in active:
            disp = vr.psi[:, None] * normals[vr.vertices]
            base = x[vr.vertices]

            def vol(alpha: float) -> float:
                return vr.patch.volume_local(base + alpha * disp)  # noqa: B023 - used within the iteration

            a0, f0 = 0.0, vol(0.0) - vr.rest_volume
            area = _vertex_areas_local(base, vr.patch.faces)
            a1 = float(np.clip(-f0 / max(float((vr.psi * area).sum()), 1e-12), -vr.max_offset, vr.max_offset))
            f1 = vol(a1) - vr.rest_volume
            for _ in range(2):
                if abs(f1 - f0) < 1e-15 or abs(a1) >= vr.max_offset:
                    break
                a2 = float(np.clip(a1 - f1 * (a1 - a0) / (f1 - f0), -vr.max_offset, vr.max_offset))
                a0, f0, a1, f1 = a1, f1, a2, vol(a2) - vr.rest_volume
            x[vr.vertices] = base + a1 * disp
        return x

    def targets(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rest-space corrective target (V, 3), LBS (V, 3), reference (V, 3)) of one pose.

        The target ``δ = M_v^{-1} (ref_v - lbs_v)`` with ``M_v`` the linear part of the vertex's
        blended LBS transform: adding ``δ`` to the rest surface before skinning reproduces the
        reference exactly (LBS is affine per vertex). Where ``M_v`` is nearly singular (two
        influences rotated ~180° apart) the inverse is damped (Tikhonov, ``damping``) so targets
        stay bounded; for well-conditioned vertices the bias is < 0.1 %.
        """
        skin = self.skin_transforms(pose)
        b = self.blended(skin)
        lbs = np.einsum("vij,vj->vi", b[:, :, :3], self.rest) + b[:, :, 3]
        ref = self.reference(pose, skin)
        mv = b[:, :, :3]
        mt = np.transpose(mv, (0, 2, 1))
        lhs = mt @ mv + self.damping * np.eye(3)
        delta = np.linalg.solve(lhs, (mt @ (ref - lbs)[..., None]))[..., 0]
        return delta, lbs, ref
