"""Training of the sparse non-linear pose correctives (paper §3.3, eq. 3-4) in numpy.

Per corrective joint j (one *group*)::

    x_j   = [6D(R(θ_a)) - 6D(I)  for a in n(j)]                  (6|n(j)|,)
    h_j   = ReLU(W_j x_j)                                         (c,)   no bias: rest -> exactly 0
    Δ_j   = Σ_u h_ju · ReLU(A_j) ⊙ P_ju                           (n_j, 3) on the support of A_j
    Δ     = Σ_j scatter(Δ_j)                                      rest-space offsets before LBS

Loss (targets ``T`` = reference - LBS mapped to rest space, in cm)::

    L = 1/(B·V) Σ_b Σ_v |Δ_bv - T_bv|²  +  λ1/V Σ_j Σ_v ReLU(A_jv)  +  λ2/V Σ_j |P_j|²

minimised with Adam (written here, analytic gradients, cosine learning-rate decay) on seeded
minibatches. After training ``ReLU(A_j)`` is folded into ``P_j``, vertices whose mask is 0 and
hidden units that never activate are dropped, and the result is written in the engine's
corrective block layout (one group per joint).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from atlas_addon.core.correctives import CorrectiveNetwork
from atlas_addon.core.model import Model
from atlas_addon.core.rotation import rot6d_feature

from .reference import ReferenceDeformer
from .regions import JointRegion, default_excluded_joints, dense_skin, joint_region, neighbourhood

__all__ = [
    "CorrectiveProblem",
    "FoldedNetwork",
    "PoseSampler",
    "TrainSettings",
    "Trainer",
    "build_problem",
    "generate_dataset",
    "loss_and_grads",
]

CM = 100.0  # training works in centimetres


@dataclass
class TrainSettings:
    seed: int = 0
    hidden: int = 24
    num_train: int = 2000
    num_holdout: int = 150
    steps: int = 1500
    batch: int = 64
    lr: float = 1e-2
    lr_final_fraction: float = 0.03
    l1: float = 1e-3  # on ReLU(A), per vertex, relative to the data term (cm² per vertex)
    l2: float = 1e-5  # on P (cm²)
    init_scale: float = 1.0
    single_fraction: float = 0.45
    pair_fraction: float = 0.30
    combined_scale: float = 0.7
    combined_probability: float = 0.5
    prune_offset: float = 1e-6  # m; folded offsets below this (every unit) are dropped
    weights_dtype: str = "float16"
    sibling_parent_names: list[str] = field(default_factory=lambda: ["wrist_l", "wrist_r", "hand_l", "hand_r"])

    def to_dict(self) -> dict:
        return asdict(self)


# ---------------------------------------------------------------------------------------------------
@dataclass
class CorrectiveProblem:
    """Everything the trainer needs that depends only on the model (not on the data)."""

    model: Model
    joints: list[int]  # corrective joints (one group each), sorted
    regions: list[JointRegion]
    feature_joints: np.ndarray  # sorted union of all inputs
    excluded: list[int]
    lower: np.ndarray  # (J, 3) pose limits
    upper: np.ndarray

    def group_input_positions(self, g: int) -> np.ndarray:
        return np.searchsorted(self.feature_joints, np.asarray(self.regions[g].inputs))


def build_problem(
    model: Model,
    deformer: ReferenceDeformer,
    settings: TrainSettings,
    excluded: list[int] | None = None,
    min_support: int = 4,
) -> CorrectiveProblem:
    excl = set(default_excluded_joints(model) if excluded is None else excluded)
    dense = dense_skin(model)
    names = model.joint_names
    sib = {names.index(n) for n in settings.sibling_parent_names if n in names}
    parents = model.joint_parents
    subtree_has_weight = np.zeros(model.num_joints, dtype=bool)
    has_w = dense.sum(axis=0) > 0
    for j in reversed(range(model.num_joints)):  # parents precede children
        subtree_has_weight[j] |= has_w[j]
        if parents[j] >= 0:
            subtree_has_weight[parents[j]] |= subtree_has_weight[j]
    joints, regions = [], []
    for j in range(model.num_joints):
        if j in excl or not subtree_has_weight[j]:
            continue
        inputs = neighbourhood(model, j, excl, sib)
        reg = joint_region(model, deformer.adj, deformer.rest, dense, j, inputs)
        if reg.vertices.size < min_support:
            continue
        joints.append(j)
        regions.append(reg)
    feats = np.array(sorted({a for r in regions for a in r.inputs}), dtype=np.int64)
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((model.num_joints, 3), -np.pi / 2)), dtype=np.float64)
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((model.num_joints, 3), np.pi / 2)), dtype=np.float64)
    return CorrectiveProblem(model, joints, regions, feats, sorted(excl), lo, hi)


# ---------------------------------------------------------------------------------------------------
class PoseSampler:
    """Poses inside the pose limits, biased towards single joints and neighbour pairs."""

    def __init__(self, problem: CorrectiveProblem, settings: TrainSettings):
        self.p = problem
        self.s = settings
        sizes = np.array([r.vertices.size for r in problem.regions], dtype=np.float64)
        w = np.sqrt(sizes)
        self.joint_prob = w / w.sum()

    def _uniform(self, rng: np.random.Generator, j: int, axes: np.ndarray, scale: float = 1.0) -> np.ndarray:
        lo, hi = self.p.lower[j] * scale, self.p.upper[j] * scale
        out = np.zeros(3)
        out[axes] = rng.uniform(lo[axes], hi[axes])
        return out

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        J = self.p.model.num_joints
        poses = np.zeros((n, J, 3))
        joints = np.asarray(self.p.joints)
        s = self.s
        for i in range(n):
            u = rng.uniform()
            if u < s.single_fraction:
                g = rng.choice(len(joints), p=self.joint_prob)
                j = int(joints[g])
                axes = np.array([rng.integers(3)]) if rng.uniform() < 0.5 else np.arange(3)
                poses[i, j] = self._uniform(rng, j, axes)
            elif u < s.single_fraction + s.pair_fraction:
                g = rng.choice(len(joints), p=self.joint_prob)
                j = int(joints[g])
                others = [a for a in self.p.regions[g].inputs if a != j and a in set(self.p.joints)]
                poses[i, j] = self._uniform(rng, j, np.arange(3), rng.uniform(0.4, 1.0))
                if others:
                    a = int(others[rng.integers(len(others))])
                    poses[i, a] = self._uniform(rng, a, np.arange(3), rng.uniform(0.4, 1.0))
            else:
                for j in joints:
                    if rng.uniform() < s.combined_probability:
                        poses[i, j] = self._uniform(rng, int(j), np.arange(3), s.combined_scale * rng.uniform(0.3, 1.0))
        return poses


def generate_dataset(deformer: ReferenceDeformer, poses: np.ndarray, support: np.ndarray, progress=None) -> np.ndarray:
    """Rest-space targets (N, |support|, 3) float32 in cm."""
    out = np.empty((poses.shape[0], support.size, 3), dtype=np.float32)
    for i, pose in enumerate(poses):
        delta, _, _ = deformer.targets(pose)
        out[i] = (delta[support] * CM).astype(np.float32)
        if progress is not None and (i + 1) % 100 == 0:
            progress(i + 1, poses.shape[0])
    return out


# ---------------------------------------------------------------------------------------------------
@dataclass
class GroupParams:
    W: np.ndarray  # (c, 6k) first layer
    P: np.ndarray  # (n, 3, c) offsets in cm (vertex-major so scatter/gather are row operations)
    A: np.ndarray  # (n,) activation mask (ReLU applied in the forward pass)
    loc: np.ndarray  # (n,) positions of the group's vertices in the target/support array
    vertices: np.ndarray  # (n,) mesh vertex indices


def init_params(
    problem: CorrectiveProblem, settings: TrainSettings, rng: np.random.Generator, support: np.ndarray
) -> list[GroupParams]:
    out = []
    c = settings.hidden
    for reg in problem.regions:
        k = 6 * len(reg.inputs)
        W = rng.normal(0.0, settings.init_scale / np.sqrt(k), (c, k))
        P = np.zeros((reg.vertices.size, 3, c))
        out.append(
            GroupParams(
                W,
                P,
                reg.mask_init.astype(np.float64).copy(),
                np.searchsorted(support, reg.vertices),
                reg.vertices.copy(),
            )
        )
    return out


def loss_and_grads(
    params: list[GroupParams], xs: list[np.ndarray], target: np.ndarray, l1: float, l2: float, need_grads: bool = True
):
    """Loss and analytic gradients for one minibatch.

    ``xs[g]`` (B, 6k) group inputs; ``target`` (U, 3, B) rest-space targets (cm) of the support
    vertices, batch last. Returns (loss, data term, [(dW, dP, dA) per group] or None).
    """
    U, _, B = target.shape
    pred = np.zeros(target.shape, dtype=np.float64)
    cache = []
    for prm, x in zip(params, xs):
        z = x @ prm.W.T  # (B, c)
        h = np.maximum(z, 0.0)
        m = np.maximum(prm.A, 0.0)
        q = prm.P * m[:, None, None]  # (n, 3, c)
        n, c = q.shape[0], q.shape[2]  # n may reach 0 when L1 empties a mask
        pred[prm.loc] += (q.reshape(3 * n, c) @ h.T).reshape(n, 3, B)
        cache.append((z, h, m, q))
    r = pred - target
    norm = 1.0 / (B * U)
    data = float(np.einsum("ijk,ijk->", r, r) * norm)
    reg1 = sum(float(np.maximum(p.A, 0).sum()) for p in params) * l1 / U
    reg2 = sum(float(np.einsum("ijk,ijk->", p.P, p.P)) for p in params) * l2 / U
    loss = data + reg1 + reg2
    if not need_grads:
        return loss, data, None
    r *= 2.0 * norm
    grads = []
    for prm, x, (z, h, m, q) in zip(params, xs, cache):
        n, c = q.shape[0], q.shape[2]
        gl = r[prm.loc].reshape(3 * n, B)
        dq = (gl @ h).reshape(n, 3, c)  # (n, 3, c)
        dP = dq * m[:, None, None]
        if l2:
            dP += (2.0 * l2 / U) * prm.P
        dm = np.einsum("nkc,nkc->n", dq, prm.P)
        dA = np.where(prm.A > 0, dm + l1 / U, 0.0)
        dh = gl.T @ q.reshape(3 * n, c)  # (B, c)
        dz = dh * (z > 0)
        grads.append((dz.T @ x, dP, dA))
    return loss, data, grads


class Adam:
    """Adam (Kingma & Ba) over the groups' (W, P, A), with support compaction."""

    def __init__(self, params: list[GroupParams], b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8):
        self.state = [[(np.zeros_like(a), np.zeros_like(a)) for a in (p.W, p.P, p.A)] for p in params]
        self.b1, self.b2, self.eps = b1, b2, eps
        self.t = 0

    def step(self, params: list[GroupParams], grads: list[tuple[np.ndarray, ...]], lr: float) -> None:
        self.t += 1
        c1 = 1.0 - self.b1**self.t
        c2 = 1.0 - self.b2**self.t
        for prm, gr, st in zip(params, grads, self.state):
            for a, g, (m, v) in zip((prm.W, prm.P, prm.A), gr, st):
                m *= self.b1
                m += (1.0 - self.b1) * g
                v *= self.b2
                v += (1.0 - self.b2) * (g * g)
                a -= (lr / c1) * m / (np.sqrt(v / c2) + self.eps)

    def compact(self, params: list[GroupParams]) -> int:
        """Remove vertices whose mask went <= 0 (they can never come back: ReLU'(A) = 0 there)."""
        removed = 0
        for prm, st in zip(params, self.state):
            keep = prm.A > 0
            if keep.all():
                continue
            removed += int((~keep).sum())
            prm.P, prm.A = prm.P[keep], prm.A[keep]
            prm.loc, prm.vertices = prm.loc[keep], prm.vertices[keep]
            st[1] = (st[1][0][keep], st[1][1][keep])
            st[2] = (st[2][0][keep], st[2][1][keep])
        return removed


# ---------------------------------------------------------------------------------------------------
class Trainer:
    def __init__(self, problem: CorrectiveProblem, settings: TrainSettings):
        self.problem = problem
        self.s = settings
        regs = problem.regions
        self.support = np.unique(np.concatenate([r.vertices for r in regs]))
        self.inputs = [problem.group_input_positions(g) for g in range(len(regs))]

    def features(self, poses: np.ndarray) -> np.ndarray:
        """(N, J, 3) poses -> (N, F, 6) features of the feature joints."""
        return rot6d_feature(poses[:, self.problem.feature_joints])

    def group_inputs(self, feats: np.ndarray) -> list[np.ndarray]:
        return [feats[:, ip].reshape(feats.shape[0], -1) for ip in self.inputs]

    @staticmethod
    def batch_targets(targets: np.ndarray, idx: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(targets[idx].transpose(1, 2, 0), dtype=np.float64)

    def train(
        self, poses: np.ndarray, targets: np.ndarray, log=None, compact_every: int = 50
    ) -> tuple[list[GroupParams], dict]:
        s = self.s
        rng = np.random.default_rng(s.seed + 1)
        params = init_params(self.problem, s, rng, self.support)
        xs_all = self.group_inputs(self.features(poses))
        opt = Adam(params)
        N = poses.shape[0]
        history = []
        t0 = time.time()
        for step in range(s.steps):
            idx = np.sort(rng.choice(N, size=min(s.batch, N), replace=False))
            xs = [x[idx] for x in xs_all]
            loss, data, grads = loss_and_grads(params, xs, self.batch_targets(targets, idx), s.l1, s.l2)
            frac = step / max(s.steps - 1, 1)
            lr = s.lr * (s.lr_final_fraction + (1 - s.lr_final_fraction) * 0.5 * (1 + np.cos(np.pi * frac)))
            opt.step(params, grads, lr)
            if (step + 1) % compact_every == 0:
                opt.compact(params)
            if step % 100 == 0 or step == s.steps - 1:
                active = sum(int((p.A > 0).sum()) for p in params)
                history.append(
                    {"step": step, "loss": round(loss, 6), "data": round(data, 6), "lr": lr, "active_vertices": active}
                )
                if log:
                    log(
                        f"step {step:5d} loss {loss:.5f} data {data:.5f} (rms {np.sqrt(data / 3) * 10:.3f} mm) "
                        f"active verts {active} lr {lr:.2e} {time.time() - t0:.0f}s"
                    )
        opt.compact(params)
        return params, {"history": history, "seconds": round(time.time() - t0, 1)}


# ---------------------------------------------------------------------------------------------------
@dataclass
class FoldedGroup:
    joint: int
    inputs: np.ndarray  # joint indices
    W: np.ndarray  # (c, 6k) float64
    vertices: np.ndarray  # (n,)
    Q: np.ndarray  # (c, n, 3) metres, float64 (mask folded in)


class FoldedNetwork:
    """The trained network after folding, in metres (training-side forward in float64)."""

    def __init__(self, num_vertices: int, feature_joints: np.ndarray, groups: list[FoldedGroup]):
        self.num_vertices = num_vertices
        self.feature_joints = np.asarray(feature_joints, dtype=np.int64)
        self.groups = groups

    @classmethod
    def fold(
        cls,
        problem: CorrectiveProblem,
        trainer: Trainer,
        params: list[GroupParams],
        activation_poses: np.ndarray,
        prune_offset: float,
    ) -> tuple[FoldedNetwork, dict]:
        """Fold ReLU(A) into P, drop dead vertices and never-active hidden units."""
        xs = trainer.group_inputs(trainer.features(activation_poses))
        groups = []
        stats = {"dropped_units": 0, "dropped_vertices_small": 0, "dropped_groups": 0}
        for g, (prm, x) in enumerate(zip(params, xs)):
            reg = problem.regions[g]
            h = np.maximum(x @ prm.W.T, 0.0)
            m = np.maximum(prm.A, 0.0)
            q = (prm.P * m[:, None, None] / CM).transpose(2, 0, 1)  # (c, n, 3) metres
            keep_v = m > 0
            small = np.abs(q).max(axis=(0, 2), initial=0.0) < prune_offset
            stats["dropped_vertices_small"] += int((keep_v & small).sum())
            keep_v &= ~small
            hmax = h.max(axis=0) if h.size else np.zeros(q.shape[0])
            keep_u = (hmax > 0) & (np.abs(q[:, keep_v]).max(axis=(1, 2), initial=0.0) > 0)
            stats["dropped_units"] += int((~keep_u).sum())
            if not keep_u.any() or not keep_v.any():
                stats["dropped_groups"] += 1
                continue
            order = np.argsort(prm.vertices[keep_v])
            groups.append(
                FoldedGroup(
                    reg.joint,
                    np.asarray(reg.inputs),
                    prm.W[keep_u].copy(),
                    prm.vertices[keep_v][order],
                    q[keep_u][:, keep_v][:, order].copy(),
                )
            )
        return cls(problem.model.num_vertices, problem.feature_joints, groups), stats

    def evaluate(self, pose: np.ndarray) -> np.ndarray:
        pose = np.asarray(pose, dtype=np.float64)
        out = np.zeros((self.num_vertices, 3))
        for grp in self.groups:
            x = rot6d_feature(pose[grp.inputs]).reshape(-1)
            h = np.maximum(grp.W @ x, 0.0)
            if h.any():
                out[grp.vertices] += np.einsum("c,cnk->nk", h, grp.Q)
        return out

    def to_arrays(self, weights_dtype: str = "float16") -> dict[str, np.ndarray]:
        fpos = {int(j): i for i, j in enumerate(self.feature_joints)}
        rows, cols, vals = [], [], []
        hoff, voff, gv, gw, gj = [0], [0], [], [], []
        for grp in self.groups:
            h0 = hoff[-1]
            c = grp.W.shape[0]
            for u in range(c):
                for ai, a in enumerate(grp.inputs):
                    for k in range(6):
                        w = grp.W[u, ai * 6 + k]
                        if w != 0.0:
                            rows.append(h0 + u)
                            cols.append(fpos[int(a)] * 6 + k)
                            vals.append(w)
            hoff.append(h0 + c)
            voff.append(voff[-1] + grp.vertices.size)
            gv.append(grp.vertices)
            gw.append(grp.Q.reshape(-1))
            gj.append(grp.joint)
        return {
            "corrective_feature_joints": self.feature_joints.astype(np.int32),
            "corrective_layer1_indices": np.array([rows, cols], dtype=np.int32).reshape(2, -1),
            "corrective_layer1_weights": np.array(vals, dtype=np.float32),
            "corrective_group_hidden_offsets": np.array(hoff, dtype=np.int32),
            "corrective_group_vertex_offsets": np.array(voff, dtype=np.int32),
            "corrective_group_vertices": (np.concatenate(gv) if gv else np.zeros(0)).astype(np.int32),
            "corrective_group_weights": (np.concatenate(gw) if gw else np.zeros(0)).astype(weights_dtype),
            "corrective_group_joints": np.array(gj, dtype=np.int32),
        }

    def quantised(self, weights_dtype: str = "float16") -> FoldedNetwork:
        """The same network with layer 1 rounded to float32 and layer 2 to ``weights_dtype``."""
        gs = [
            FoldedGroup(
                g.joint,
                g.inputs,
                g.W.astype(np.float32).astype(np.float64),
                g.vertices,
                g.Q.astype(weights_dtype).astype(np.float64),
            )
            for g in self.groups
        ]
        return FoldedNetwork(self.num_vertices, self.feature_joints, gs)

    def network(self, weights_dtype: str = "float16") -> CorrectiveNetwork:
        return CorrectiveNetwork.from_arrays(self.to_arrays(weights_dtype), self.num_vertices)


def data_hash(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def settings_json(obj) -> str:
    return json.dumps(obj, sort_keys=True)
