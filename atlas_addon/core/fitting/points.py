"""Model points and their analytic Jacobians (bpy-free).

Every point the fitter uses — a keypoint regressor row, a vertex, a surface point inside a triangle,
a joint, a point fixed in a joint's frame — is a weighted sum of points rigidly attached to joints:

    p_m = Σ_k  G_k · IB_k · X_mk        (G_k posed world similarity, IB_k inverse bind, as in LBS)

with ``X_mk = Σ_terms w · x̃`` (rest-space positions, homogeneous weight ``a_mk = Σ w``). Vertices
enter through their skin weights, so a regressor row becomes a handful of (point, joint) *pairs*;
a skinned vertex is the special case of one vertex term. Because x̃ is linear in the surface shape
β^s, ``X(β) = X_0 + Σ β_n XS_n + X_Δ(θ)`` (X_Δ: pose correctives, re-aggregated per evaluation).

Derivatives (all exact for the corrective-free forward; the corrective offsets are re-evaluated
at every step but their own derivative is left out, see docs/fitting.md):

* global translation: ``∂p_m = a_m I``; global rotation angle l: ``ω_l × (p_m − a_m t_g)``;
* pose angle l of joint j: ``ω_jl × (P_mj − A_mj t_j)`` with ``P_mj = Σ_{k below j} Y_mk``, ``A_mj``
  likewise over ``a_mk``, and ``ω_jl`` the world axis (``rotation.euler_xyz_axes``);
* local translation δ of joint j (length attributes): ``A_mj s_p R_p δ``; log2 scale of joint j
  (scale attributes): ``ln 2 (P_mj − A_mj t_j)``; skeleton latents through ``ℓ = ℓ̄ + β^k K``;
* surface shape: ``Σ_k M_k XS_n,mk`` (M_k the linear part of ``G_k IB_k``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..kinematics import SkeletonState, parent_frames, subtree_matrix
from ..params import Params
from ..rotation import euler_xyz_axes, euler_xyz_to_matrix

__all__ = ["BodyEval", "BodyPoints", "evaluate_body"]

LN2 = float(np.log(2.0))


@dataclass
class BodyEval:
    """Everything the points need from one evaluation of the skeleton (float64)."""

    params: Params  # resolved
    attributes: np.ndarray  # ℓ (A,)
    state: SkeletonState
    skin: np.ndarray  # (J, 3, 4) G_k IB_k
    parent_rotations: np.ndarray  # (J, 3, 3)
    parent_scales: np.ndarray  # (J,)
    corrective_offsets: np.ndarray | None  # (V, 3) or None


def evaluate_body(model, params: Params, correctives: bool = True) -> BodyEval:
    """Skeleton, skinning transforms and (optionally) corrective offsets of ``params``."""
    p = params.resolved(model)
    ell = model.skeletal_attributes(p)
    state = model.skeleton(p, ell)
    skin = (state.matrices @ model.inverse_bind)[:, :3, :]
    pr, ps = parent_frames(state, model.joint_parents, euler_xyz_to_matrix(p.global_rotation))
    delta = None
    if correctives and model.correctives is not None and p.pose.any():
        delta = model.correctives.evaluate(p.pose)
    return BodyEval(p, ell, state, skin, pr, ps, delta)


class BodyPoints:
    """M model points as (point, joint) pairs; see the module docstring.

    Build with :meth:`from_terms` (vertex terms ``(point, vertex, weight)`` and fixed terms
    ``(point, joint, rest position, weight)``), :meth:`for_vertices` or :meth:`for_surface`.
    """

    def __init__(
        self,
        model,
        num_points: int,
        vertex_terms: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        fixed_terms: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
        base_rest: np.ndarray | None = None,
    ):
        J = model.num_joints
        self.model = model
        self.num_points = int(num_points)
        keys, xs, ws, shape_rows = [], [], [], []
        vt_pair_src = None
        base = model.template if base_rest is None else base_rest
        if vertex_terms is not None:
            m, v, w = (np.asarray(a) for a in vertex_terms)
            m = m.astype(np.int64)
            v = v.astype(np.int64)
            w = w.astype(np.float64)
            si = model.skin_indices[v]  # (n, I)
            sw = model.skin_weights[v].astype(np.float64) * w[:, None]
            keep = sw != 0
            tm = np.repeat(m, si.shape[1]).reshape(si.shape)[keep]
            tv = np.repeat(v, si.shape[1]).reshape(si.shape)[keep]
            tk = si[keep]
            tw = sw[keep]
            keys.append(tm * J + tk)
            xs.append(np.asarray(base, dtype=np.float64)[tv])
            ws.append(tw)
            shape_rows.append(tv)
            vt_pair_src = (tv, tw)
        nv = sum(k.size for k in keys)
        if fixed_terms is not None:
            fm, fk, fx, fw = (np.asarray(a) for a in fixed_terms)
            keys.append(fm.astype(np.int64) * J + fk.astype(np.int64))
            xs.append(np.asarray(fx, dtype=np.float64).reshape(-1, 3))
            ws.append(np.asarray(fw, dtype=np.float64))
        key = np.concatenate(keys) if keys else np.zeros(0, dtype=np.int64)
        x = np.concatenate(xs) if xs else np.zeros((0, 3))
        w = np.concatenate(ws) if ws else np.zeros(0)
        uniq, inv = np.unique(key, return_inverse=True)
        P = uniq.size
        self.pair_point = uniq // J
        self.pair_joint = uniq % J
        self.pair_weight = np.bincount(inv, weights=w, minlength=P)
        self.pair_rest = np.stack([np.bincount(inv, weights=w * x[:, c], minlength=P) for c in range(3)], axis=1)
        # start of each point's run of pairs (pairs are sorted point-major)
        self._starts = np.searchsorted(self.pair_point, np.arange(self.num_points))
        self._has_pairs = np.isin(np.arange(self.num_points), self.pair_point)
        # surface shape basis aggregated onto the pairs: (P, 3, S)
        S = model.num_shape
        self.pair_shape = np.zeros((P, 3, S))
        self._vt = None
        if vt_pair_src is not None and nv:
            tv, tw = vt_pair_src
            inv_v = inv[:nv]
            self._vt = (inv_v, tv, tw)
            if S:
                basis = model.shape_basis[:, tv, :].astype(np.float64) * tw[None, :, None]  # (S, n, 3)
                for c in range(3):
                    for s in range(S):
                        self.pair_shape[:, c, s] = np.bincount(inv_v, weights=basis[s, :, c], minlength=P)
        D = subtree_matrix(model.joint_parents)
        self._below = D[self.pair_joint]  # (P, J): joint j is k_p or an ancestor of k_p
        self.point_weight = self._reduce(self.pair_weight)  # a_m (M,)
        self.subtree_weight = self._reduce(self._below * self.pair_weight[:, None])  # A_mj (M, J)

    # -------------------------------------------------------------- construction helpers
    @classmethod
    def from_terms(cls, model, num_points, vertex_terms=None, fixed_terms=None, base_rest=None) -> BodyPoints:
        return cls(model, num_points, vertex_terms, fixed_terms, base_rest)

    @classmethod
    def for_vertices(cls, model, vertices: np.ndarray, base_rest: np.ndarray | None = None) -> BodyPoints:
        v = np.asarray(vertices, dtype=np.int64)
        return cls(model, v.size, (np.arange(v.size), v, np.ones(v.size)), base_rest=base_rest)

    @classmethod
    def for_surface(
        cls, model, faces: np.ndarray, barycentrics: np.ndarray, base_rest: np.ndarray | None = None
    ) -> BodyPoints:
        """Points inside triangles ``faces`` (N,) with barycentric weights (N, 3)."""
        tri = model.faces[np.asarray(faces, dtype=np.int64)]
        n = tri.shape[0]
        m = np.repeat(np.arange(n), 3)
        return cls(
            model, n, (m, tri.reshape(-1), np.asarray(barycentrics, dtype=np.float64).reshape(-1)), None, base_rest
        )

    @classmethod
    def for_joints(cls, model, joints: np.ndarray) -> BodyPoints:
        j = np.asarray(joints, dtype=np.int64)
        rest = model.joint_rest_matrices[j, :3, 3]
        return cls(model, j.size, None, (np.arange(j.size), j, rest, np.ones(j.size)))

    # -------------------------------------------------------------- evaluation
    def _reduce(self, per_pair: np.ndarray) -> np.ndarray:
        """Sum rows of a per-pair array into per-point rows."""
        out = np.zeros((self.num_points, *per_pair.shape[1:]))
        if per_pair.shape[0] == 0:
            return out
        sums = np.add.reduceat(per_pair, np.minimum(self._starts, per_pair.shape[0] - 1), axis=0)
        out[self._has_pairs] = sums[self._has_pairs]
        return out

    def pair_rest_positions(self, body: BodyEval) -> np.ndarray:
        """``X_p`` (P, 3) for the body's shape and corrective offsets."""
        x = self.pair_rest
        p = body.params
        if p.shape.size and p.shape.any():
            x = x + self.pair_shape @ p.shape
        if body.corrective_offsets is not None and self._vt is not None:
            inv_v, tv, tw = self._vt
            d = body.corrective_offsets[tv] * tw[:, None]
            x = x + np.stack([np.bincount(inv_v, weights=d[:, c], minlength=x.shape[0]) for c in range(3)], axis=1)
        return x

    def _pair_world(self, body: BodyEval) -> np.ndarray:
        sk = body.skin[self.pair_joint]  # (P, 3, 4)
        x = self.pair_rest_positions(body)
        return np.einsum("pij,pj->pi", sk[:, :, :3], x) + sk[:, :, 3] * self.pair_weight[:, None]

    def positions(self, body: BodyEval) -> np.ndarray:
        """World positions (M, 3)."""
        return self._reduce(self._pair_world(body))

    def jacobian(
        self,
        body: BodyEval,
        pose_joints: np.ndarray,
        blocks: tuple[str, ...] = ("grot", "gtrans", "pose", "skel", "shape"),
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(positions (M, 3), {block: (M, 3, n) derivative}) for the requested parameter blocks.

        Blocks: ``grot`` (3 Euler angles of the global rotation), ``gtrans`` (3), ``pose`` (3 Euler
        angles for each joint of ``pose_joints``, joint-major), ``skel`` (K latents), ``shape`` (S),
        ``attr`` (A attributes ℓ directly).
        """
        model = self.model
        Y = self._pair_world(body)
        pos = self._reduce(Y)
        out: dict[str, np.ndarray] = {}
        st = body.state
        t = st.translations
        M = self.num_points
        need_sub = any(b in blocks for b in ("pose", "skel", "attr"))
        if need_sub:
            Pmj = self._reduce(self._below[:, :, None] * Y[:, None, :])  # (M, J, 3)
            rel = Pmj - self.subtree_weight[:, :, None] * t[None]  # (M, J, 3)
        if "gtrans" in blocks:
            out["gtrans"] = self.point_weight[:, None, None] * np.eye(3)[None]
        if "grot" in blocks:
            g = body.params.global_rotation
            rg = euler_xyz_to_matrix(g)
            axes = euler_xyz_axes(g)  # in the world frame already (base = identity)
            relg = pos - self.point_weight[:, None] * body.params.global_translation[None]
            out["grot"] = np.cross(axes[None, :, :], relg[:, None, :]).transpose(0, 2, 1)
            del rg
        if "pose" in blocks:
            pj = np.asarray(pose_joints, dtype=np.int64)
            # world axes: R_p · PreRot_j · axes(θ_j)
            base = body.parent_rotations[pj] @ model.prerotation_matrices[pj]  # (n, 3, 3)
            ax = np.einsum("nij,nlj->nli", base, euler_xyz_axes(body.params.pose[pj]))  # (n, 3 angles, 3)
            d = np.cross(ax[None, :, :, :], rel[:, pj, None, :])  # (M, n, 3 angles, 3 coords)
            out["pose"] = d.reshape(M, -1, 3).transpose(0, 2, 1)
        if "skel" in blocks or "attr" in blocks:
            J, A = model.num_joints, model.num_attributes
            tw = (body.parent_rotations * body.parent_scales[:, None, None]) @ model.attribute_translation.reshape(
                J, 3, A
            )
            d_attr = np.einsum("mj,jca->mca", self.subtree_weight, tw) + LN2 * np.einsum(
                "mjc,ja->mca", rel, model.attribute_scale
            )
            if "attr" in blocks:
                out["attr"] = d_attr
            if "skel" in blocks:
                out["skel"] = d_attr @ model.skeleton_basis.T
        if "shape" in blocks:
            lin = body.skin[self.pair_joint][:, :, :3]  # (P, 3, 3)
            out["shape"] = self._reduce(np.einsum("pij,pjs->pis", lin, self.pair_shape))
        return pos, out
