"""Sparse non-linear pose correctives (paper eq. 3-4; MHR/ATLAS storage).

Storage (see docs/model_format.md, block ``correctives``):

* features ``f = 6D(R(θ_a)) - 6D(I)`` for the joints ``a`` listed in ``corrective_feature_joints``
  (joint-major, 6 values each; R = Rz·Ry·Rx of the pose Euler, without the rest rotation);
* first layer ``h = ReLU(W1 f + b1)`` with ``W1`` sparse (COO ``corrective_layer1_indices``);
* hidden units are partitioned into *groups* g (contiguous ranges); group g writes only the
  vertices ``corrective_group_vertices[g]`` with a dense second layer ``P_g`` of shape
  ``(c_g, n_g, 3)`` (the activation mask ``ReLU(A_j)`` is already folded into ``P_g``);
* ``Δ = Σ_g scatter(h_g @ P_g)`` is added to the rest surface before skinning.

The per-joint ATLAS design is one group per joint j (hidden units fed by n(j)); MHR's layout is a
single group holding all hidden units and all vertices. :class:`CorrectiveState` evaluates
incrementally: a group is recomputed only when one of its input joints changed.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .rotation import rot6d, rot6d_feature

_I6 = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])

__all__ = ["CorrectiveGroup", "CorrectiveNetwork", "CorrectiveState"]


@dataclass
class CorrectiveGroup:
    inputs: np.ndarray  # positions in feature_joints used by this group (sorted)
    w1: np.ndarray  # (c, 6 * len(inputs)) float64, dense
    b1: np.ndarray  # (c,)
    vertices: np.ndarray  # (n,) int64
    w2: np.ndarray  # (c, 3n) float32
    joint: int  # joint the group belongs to (-1 = none)


class CorrectiveNetwork:
    """The corrective function of one model. Immutable after construction; stateless evaluation."""

    #: a size bucket of the batched second layer holds groups within this factor of its smallest in
    #: vertex count and hidden units (padding <= BUCKET_RATIO**2 x the stored layer, a full pass
    #: reads the padded bytes: the pass is memory-bound)
    BUCKET_RATIO = 1.3  # default body: 3.9 MB padded for 3.6 MB stored (4.97 MB at 2.0), 12 buckets

    def __init__(
        self,
        num_vertices: int,
        feature_joints: np.ndarray,
        layer1_indices: np.ndarray,
        layer1_weights: np.ndarray,
        group_hidden_offsets: np.ndarray,
        group_vertex_offsets: np.ndarray,
        group_vertices: np.ndarray,
        group_weights: np.ndarray,
        layer1_bias: np.ndarray | None = None,
        group_joints: np.ndarray | None = None,
    ):
        self.num_vertices = int(num_vertices)
        self.feature_joints = np.asarray(feature_joints, dtype=np.int64)
        hoff = np.asarray(group_hidden_offsets, dtype=np.int64)
        voff = np.asarray(group_vertex_offsets, dtype=np.int64)
        rows = np.asarray(layer1_indices[0], dtype=np.int64)
        cols = np.asarray(layer1_indices[1], dtype=np.int64)
        vals = np.asarray(layer1_weights, dtype=np.float64)
        H = int(hoff[-1]) if hoff.size else 0
        bias = np.zeros(H) if layer1_bias is None else np.asarray(layer1_bias, dtype=np.float64)
        self.num_hidden = H
        self.groups: list[CorrectiveGroup] = []
        gw = np.asarray(group_weights)
        woff = 0
        row_group = np.searchsorted(hoff, rows, side="right") - 1
        order = np.argsort(row_group, kind="stable")
        rows, cols, vals, row_group = rows[order], cols[order], vals[order], row_group[order]
        bounds = np.searchsorted(row_group, np.arange(hoff.size))
        for g in range(hoff.size - 1):
            h0, h1 = hoff[g], hoff[g + 1]
            c = h1 - h0
            r = rows[bounds[g] : bounds[g + 1]] - h0
            cc = cols[bounds[g] : bounds[g + 1]]
            v = vals[bounds[g] : bounds[g + 1]]
            inputs = np.unique(cc // 6)
            local = np.searchsorted(inputs, cc // 6) * 6 + cc % 6
            w1 = np.zeros((c, 6 * inputs.size))
            np.add.at(w1, (r, local), v)
            verts = np.asarray(group_vertices[voff[g] : voff[g + 1]], dtype=np.int64)
            n = verts.size
            w2 = np.asarray(gw[woff : woff + c * n * 3], dtype=np.float32).reshape(c, n * 3)
            woff += c * n * 3
            joint = -1 if group_joints is None else int(group_joints[g])
            self.groups.append(CorrectiveGroup(inputs, w1, bias[h0:h1].copy(), verts, w2, joint))
        # flat first layer for the batched full evaluation
        self._l1_rows, self._l1_cols, self._l1_vals, self._bias = rows, cols, vals, bias
        self._buckets = self._make_buckets()
        self._all_outputs = (  # the scatter index of a pass with every bucket active (playback)
            np.concatenate([out for _, out, _ in self._buckets]) if self._buckets else np.zeros(0, dtype=np.int64)
        )
        # input position -> groups reading it
        self.groups_of_input: list[list[int]] = [[] for _ in range(self.feature_joints.size)]
        for g, grp in enumerate(self.groups):
            for i in grp.inputs:
                self.groups_of_input[int(i)].append(g)
        self.active_vertices = (
            np.unique(np.concatenate([g.vertices for g in self.groups])) if self.groups else np.zeros(0, dtype=np.int64)
        )

    def _make_buckets(self):
        """Groups batched by vertex count (padded to the bucket's largest), so a full evaluation is
        a handful of batched products instead of one small product per group. A bucket's groups
        differ by at most 2x in vertex count and in hidden units, so padding never holds more than
        8x the stored second layer (whatever mix of group sizes a file has)."""
        V, H = self.num_vertices, self.num_hidden
        order = sorted(range(len(self.groups)), key=lambda g: self.groups[g].vertices.size)
        starts = np.concatenate([[0], np.cumsum([g.w2.shape[0] for g in self.groups])]).astype(np.int64)
        buckets = []
        i = 0
        while i < len(order):
            n0 = max(self.groups[order[i]].vertices.size, 1)
            c0 = self.groups[order[i]].w2.shape[0]
            j = i
            r = self.BUCKET_RATIO
            while (
                j < len(order)
                and self.groups[order[j]].vertices.size <= r * n0
                and c0 <= r * self.groups[order[j]].w2.shape[0]
                and self.groups[order[j]].w2.shape[0] <= r * c0
            ):
                j += 1
            ids = order[i:j]
            n = max(self.groups[g].vertices.size for g in ids)
            c = max(self.groups[g].w2.shape[0] for g in ids)
            hid = np.full((len(ids), c), H, dtype=np.int64)  # H = a padding slot that is always 0
            out = np.full((len(ids), 3 * n), 3 * V, dtype=np.int64)  # 3V = a padding output slot
            w2 = np.zeros((len(ids), c, 3 * n), dtype=np.float32)
            for k, g in enumerate(ids):
                grp = self.groups[g]
                cg, ng = grp.w2.shape[0], grp.vertices.size
                hid[k, :cg] = starts[g] + np.arange(cg)
                out[k, : 3 * ng] = (3 * grp.vertices[:, None] + np.arange(3)).reshape(-1)
                w2[k, :cg, : 3 * ng] = grp.w2
            buckets.append((hid, out.reshape(-1), w2))
            i = j
        return buckets

    def hidden_all(self, feats: np.ndarray) -> np.ndarray:
        """All hidden activations (H,) from features (F, 6) in one sparse pass."""
        f = np.asarray(feats, dtype=np.float64).reshape(-1)
        pre = np.bincount(self._l1_rows, weights=self._l1_vals * f[self._l1_cols], minlength=self.num_hidden)
        return np.maximum(pre + self._bias, 0.0)

    def offsets_from_hidden(self, h: np.ndarray) -> np.ndarray:
        """(V, 3) float64 offsets from all hidden activations (H,) (batched second layer): one
        batched product per size bucket, one scatter for all (buckets with no active unit skipped)."""
        V = self.num_vertices
        hp = np.zeros(self.num_hidden + 1, dtype=np.float32)
        hp[:-1] = h
        contribs, outs = [], []
        for hid, out, w2 in self._buckets:
            hb = hp[hid]
            if not hb.any():
                continue
            contribs.append(np.einsum("gu,gun->gn", hb, w2).reshape(-1))
            outs.append(out)
        if not contribs:
            return np.zeros((V, 3))
        index = self._all_outputs if len(outs) == len(self._buckets) else np.concatenate(outs)
        flat = np.bincount(index, weights=np.concatenate(contribs), minlength=3 * V + 1)
        return flat[: 3 * V].reshape(V, 3)

    # ------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], num_vertices: int) -> CorrectiveNetwork | None:
        if "corrective_feature_joints" not in arrays:
            return None
        return cls(
            num_vertices,
            arrays["corrective_feature_joints"],
            arrays["corrective_layer1_indices"],
            arrays["corrective_layer1_weights"],
            arrays["corrective_group_hidden_offsets"],
            arrays["corrective_group_vertex_offsets"],
            arrays["corrective_group_vertices"],
            arrays["corrective_group_weights"],
            arrays.get("corrective_layer1_bias"),
            arrays.get("corrective_group_joints"),
        )

    @property
    def num_groups(self) -> int:
        return len(self.groups)

    @property
    def is_empty(self) -> bool:
        return self.num_hidden == 0

    def features(self, pose: np.ndarray) -> np.ndarray:
        """``(J, 3)`` Euler pose -> ``(F, 6)`` features of the feature joints."""
        return rot6d_feature(np.asarray(pose, dtype=np.float64)[self.feature_joints])

    def features_from_rotations(self, rotations: np.ndarray) -> np.ndarray:
        """``(J, 3, 3)`` local pose rotations (no rest rotation) -> ``(F, 6)`` features.

        Lets callers that hold rotation matrices (e.g. Blender pose bones in any rotation mode)
        skip the Euler conversion.
        """
        return rot6d(np.asarray(rotations, dtype=np.float64)[self.feature_joints]) - _I6

    def group_hidden(self, g: int, feats: np.ndarray) -> np.ndarray:
        grp = self.groups[g]
        return np.maximum(grp.w1 @ feats[grp.inputs].reshape(-1) + grp.b1, 0.0)

    def evaluate(self, pose: np.ndarray) -> np.ndarray:
        """Full evaluation: ``(J, 3)`` pose -> ``(V, 3)`` float64 rest-space offsets."""
        if not self.groups:
            return np.zeros((self.num_vertices, 3), dtype=np.float64)
        return self.offsets_from_hidden(self.hidden_all(self.features(pose)))

    def evaluate_per_group(self, pose: np.ndarray) -> np.ndarray:
        """Reference evaluation, one group at a time (same result as :meth:`evaluate`)."""
        feats = self.features(pose)
        delta = np.zeros((self.num_vertices, 3), dtype=np.float64)
        for g, grp in enumerate(self.groups):
            h = self.group_hidden(g, feats)
            if not h.any():
                continue
            delta[grp.vertices] += (h.astype(np.float32) @ grp.w2).reshape(-1, 3)
        return delta

    def new_state(self) -> CorrectiveState:
        return CorrectiveState(self)


class CorrectiveState:
    """Incremental evaluator: remembers the last features and hidden activations.

    ``update(pose)`` recomputes only groups whose input joints changed and patches the running
    offsets with ``P_g^T (h_new - h_old)``. When every hidden unit is zero the offsets are reset
    to exact zeros, so the rest pose always gives exactly zero correctives. The hidden activations
    are one flat array (``hidden_flat``); ``hidden[g]`` are views of it, so the batched path (most
    groups changed: playback) compares and replaces them in one operation.
    """

    #: bytes of full evaluations remembered per state (~190 poses of the default body, 8 s at 24 fps):
    #: playback that loops over the same frames evaluates each pose once
    MEMO_BYTES = 32 << 20

    def __init__(self, net: CorrectiveNetwork):
        self.net = net
        self._memo: OrderedDict[bytes, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self._memo_bytes = 0
        self.memo_hits = 0
        self._starts = np.concatenate([[0], np.cumsum([g.w2.shape[0] for g in net.groups])]).astype(np.int64)
        self.delta = np.zeros((net.num_vertices, 3), dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Back to the rest pose (features zero; hidden units at their bias activation). The memo is
        kept: it is a pure function of the features."""
        net = self.net
        self.features = np.zeros((net.feature_joints.size, 6))
        self.hidden_flat = np.zeros(int(self._starts[-1]))
        self.hidden = [self.hidden_flat[self._starts[g] : self._starts[g + 1]] for g in range(len(net.groups))]
        for g, grp in enumerate(net.groups):
            if grp.b1.any():
                self.hidden[g][:] = np.maximum(grp.b1, 0.0)
        self.last_groups_recomputed = 0
        self.last_changed = False
        self._rebuild()

    def _rebuild(self) -> None:
        self.delta = np.zeros((self.net.num_vertices, 3), dtype=np.float64)
        for g, grp in enumerate(self.net.groups):
            h = self.hidden[g]
            if h.any():
                self.delta[grp.vertices] += (h.astype(np.float32) @ grp.w2).reshape(-1, 3)

    def update(
        self,
        pose: np.ndarray | None = None,
        rotations: np.ndarray | None = None,
        epsilon: float = 0.0,
        tolerance: float = 0.0,
    ) -> bool:
        """Bring the offsets up to date with ``pose`` (J, 3) Euler XYZ, or with ``rotations``
        (J, 3, 3) local pose rotation matrices. Feature entries with ``|f| <= epsilon`` are snapped
        to zero (hosts with float32 matrices pass ~1e-6 so a rest pose gives exactly zero). An input
        joint counts as changed only if one of its features moved by more than ``tolerance``
        (0 = any change). Returns True when ``delta`` changed."""
        net = self.net
        if rotations is not None:
            feats = net.features_from_rotations(rotations)
        elif pose is not None:
            feats = net.features(pose)
        else:
            raise ValueError("CorrectiveState.update needs a pose or rotations")
        if epsilon > 0.0:
            feats[np.abs(feats) <= epsilon] = 0.0
        if tolerance > 0.0:
            changed_inputs = np.nonzero(np.any(np.abs(feats - self.features) > tolerance, axis=1))[0]
        else:
            changed_inputs = np.nonzero(np.any(feats != self.features, axis=1))[0]
        self.last_groups_recomputed = 0
        self.last_changed = False
        if changed_inputs.size == 0:
            return False
        self.features[changed_inputs] = feats[changed_inputs]
        # many joints moved (playback): skip the group bookkeeping, one batched pass
        many = changed_inputs.size > len(net.groups_of_input) // 4
        groups = [] if many else sorted({g for i in changed_inputs for g in net.groups_of_input[int(i)]})
        if many or len(groups) > max(8, len(net.groups) // 4):  # most groups touched: batched is faster
            self.last_groups_recomputed = len(net.groups) if many else len(groups)
            return self._full(self.features)
        any_delta = False
        for g in groups:
            h_new = net.group_hidden(g, self.features)
            h_old = self.hidden[g]
            self.last_groups_recomputed += 1
            diff = h_new - h_old
            if not diff.any():
                continue
            grp = net.groups[g]
            self.delta[grp.vertices] += (diff.astype(np.float32) @ grp.w2).reshape(-1, 3)
            h_old[:] = h_new
            any_delta = True
        if any_delta and not self.hidden_flat.any():
            self.delta[:] = 0.0
        self.last_changed = any_delta
        return any_delta

    def _full(self, feats: np.ndarray) -> bool:
        """Every group from ``feats`` in one batched pass, remembered by the exact features (a pure
        function of them: a pose seen before, e.g. a looping playback, costs a lookup)."""
        key = feats.tobytes()
        hit = self._memo.get(key)
        if hit is not None:
            self._memo.move_to_end(key)
            self.memo_hits += 1
            h_all, delta32 = hit
        else:
            h_all = self.net.hidden_all(feats)
            delta = self.net.offsets_from_hidden(h_all) if h_all.any() else np.zeros_like(self.delta)
            delta32 = delta.astype(np.float32)
            self._remember(key, h_all, delta32)
        changed = not np.array_equal(h_all, self.hidden_flat)
        if changed:
            self.hidden_flat[:] = h_all
            self.delta = delta32.astype(np.float64) if hit is not None else delta
        self.last_changed = changed
        return changed

    def clear_memo(self) -> None:
        """Forget the remembered full evaluations (memory; benchmarks of first passes)."""
        self._memo.clear()
        self._memo_bytes = 0

    def _remember(self, key: bytes, h_all: np.ndarray, delta32: np.ndarray) -> None:
        size = len(key) + h_all.nbytes + delta32.nbytes
        if size > self.MEMO_BYTES:
            return
        self._memo[key] = (h_all, delta32)
        self._memo_bytes += size
        while self._memo_bytes > self.MEMO_BYTES:
            old_key, (h, d) = self._memo.popitem(last=False)
            self._memo_bytes -= len(old_key) + h.nbytes + d.nbytes
