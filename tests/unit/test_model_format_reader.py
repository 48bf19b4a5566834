"""docs/model_format.md is complete: a reader written only from it reproduces Model.forward.

``SpecReader`` below uses numpy's own npz loader (not the add-on's reader) and follows §5 of the
document step by step in float64, with nothing taken from ``atlas_addon.core`` but the file. It is
compared with ``Model.forward`` on the built-in default body and on the synthetic test model, on
random identities, expressions, poses and global transforms, with correctives on and off, to the
tolerance the document states (§5.10). If the document and the engine ever disagree, this fails.
"""

import json

import numpy as np
import pytest

from atlas_addon.core import Params, default_model_path, load_model
from atlas_addon.core.testing import make_test_model

# §5.10: an implementation computing in float64 agrees with the float32 output to this (m)
SPEC_TOLERANCE = 1e-5


def euler_xyz(e):
    """§2: R = Rz(z) · Ry(y) · Rx(x) for rows of (x, y, z)."""
    e = np.asarray(e, dtype=np.float64).reshape(-1, 3)
    cx, cy, cz = np.cos(e).T
    sx, sy, sz = np.sin(e).T
    rx = np.zeros((len(e), 3, 3))
    ry, rz = rx.copy(), rx.copy()
    rx[:, 0, 0] = 1
    rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = cx, -sx, sx, cx
    ry[:, 1, 1] = 1
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 2, 0], ry[:, 2, 2] = cy, sy, -sy, cy
    rz[:, 2, 2] = 1
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = cz, -sz, sz, cz
    return rz @ ry @ rx


def quat_xyzw(q):
    """§2: quaternions (x, y, z, w), normalised by the reader."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


class SpecReader:
    """Only what docs/model_format.md says, in float64."""

    def __init__(self, path):
        z = np.load(path, allow_pickle=False)  # §7
        self.a = {k: z[k] for k in z.files}
        self.meta = json.loads(str(self.a["metadata"][()]))
        a = self.a
        self.V, self.J = a["template"].shape[0], a["joint_parents"].shape[0]
        self.A = a["skeleton_mean"].shape[0]
        self.parents = a["joint_parents"].astype(np.int64)
        self.prerot = quat_xyzw(a["joint_prerotations"])
        # §4.1 / §5.8: skin weights renormalised on load
        w = a["skin_weights"].astype(np.float64)
        self.skin_w = w / w.sum(axis=1, keepdims=True)
        # §5.2: per-joint attribute effect; duplicate table rows add up
        self.dt = np.zeros((self.J, 3, self.A))
        np.add.at(
            self.dt,
            (
                a["attribute_translation_joints"].astype(int),
                slice(None),
                a["attribute_translation_attributes"].astype(int),
            ),
            a["attribute_translation_vectors"].astype(np.float64),
        )
        self.ds = np.zeros((self.J, self.A))
        np.add.at(
            self.ds,
            (a["attribute_scale_joints"].astype(int), a["attribute_scale_attributes"].astype(int)),
            a["attribute_scale_weights"].astype(np.float64),
        )
        # §5.5: the template skeleton is FK with ℓ = 0 (not skeleton_mean), zero pose, no global transform
        t0, r0, s0 = self.fk(np.zeros(self.A), np.zeros((self.J, 3)), np.eye(3), np.zeros(3))
        self.inverse_bind = np.linalg.inv(self.similarity(t0, r0, s0))

    @staticmethod
    def similarity(t, r, s):
        m = np.zeros((len(t), 4, 4))
        m[:, :3, :3] = r * s[:, None, None]
        m[:, :3, 3] = t
        m[:, 3, 3] = 1.0
        return m

    def fk(self, ell, pose, g_rot, g_t):
        """§5.3-5.4."""
        a = self.a
        t_loc = a["joint_offsets"].astype(np.float64) + np.einsum("jca,a->jc", self.dt, ell)
        r_loc = self.prerot @ euler_xyz(pose)
        s_loc = 2.0 ** (self.ds @ ell)
        t, r, s = np.zeros((self.J, 3)), np.zeros((self.J, 3, 3)), np.zeros(self.J)
        for j in range(self.J):
            p = self.parents[j]
            tp, rp, sp = (g_t, g_rot, 1.0) if p < 0 else (t[p], r[p], s[p])
            t[j] = tp + sp * rp @ t_loc[j]
            r[j] = rp @ r_loc[j]
            s[j] = sp * s_loc[j]
        return t, r, s

    def correctives(self, pose):
        """§5.7."""
        a = self.a
        if "corrective_feature_joints" not in a:
            return np.zeros((self.V, 3))
        rot = euler_xyz(pose[a["corrective_feature_joints"].astype(int)])
        six = np.concatenate([rot[:, :, 0], rot[:, :, 1]], axis=1)  # [R00, R10, R20, R01, R11, R21]
        f = (six - np.array([1.0, 0, 0, 0, 1, 0])).reshape(-1)
        hoff = a["corrective_group_hidden_offsets"].astype(int)
        voff = a["corrective_group_vertex_offsets"].astype(int)
        H = hoff[-1]
        rows, cols = a["corrective_layer1_indices"].astype(int)
        pre = np.zeros(H)
        np.add.at(pre, rows, a["corrective_layer1_weights"].astype(np.float64) * f[cols])
        if "corrective_layer1_bias" in a:
            pre += a["corrective_layer1_bias"]
        h = np.maximum(pre, 0.0)
        gw = a["corrective_group_weights"].astype(np.float64)
        delta, woff = np.zeros((self.V, 3)), 0
        for g in range(hoff.size - 1):
            c, verts = hoff[g + 1] - hoff[g], a["corrective_group_vertices"][voff[g] : voff[g + 1]].astype(int)
            block = gw[woff : woff + c * verts.size * 3].reshape(c, verts.size * 3)
            woff += block.size
            delta[verts] += (h[hoff[g] : hoff[g + 1]] @ block).reshape(-1, 3)
        return delta

    def forward(self, p: Params, correctives=True):
        a = self.a
        ell = a["skeleton_mean"] + p.skeleton @ a["skeleton_basis"] + p.skeletal_attributes  # §5.1
        t, r, s = self.fk(ell, p.pose, euler_xyz(p.global_rotation)[0], p.global_translation)
        x = a["template"].astype(np.float64) + np.einsum("n,nvc->vc", p.shape, a["shape_basis"].astype(np.float64))
        if "expression_offsets" in a:  # §4.2: each vertex at most once per expression
            offs = a["expression_offsets"].astype(int)
            for m in range(offs.size - 1):
                sl = slice(offs[m], offs[m + 1])
                x[a["expression_vertices"][sl].astype(int)] += p.expression[m] * a["expression_deltas"][sl]
        if correctives:
            x = x + self.correctives(p.pose)
        skin = self.similarity(t, r, s) @ self.inverse_bind  # §5.8
        idx = a["skin_indices"].astype(int)
        m = np.einsum("vk,vkij->vij", self.skin_w, skin[idx])
        verts = np.einsum("vij,vj->vi", m[:, :3, :3], x) + m[:, :3, 3]
        return verts, t


def random_params(model, rng, scale=1.0):
    J = model.num_joints
    return Params(
        shape=rng.normal(0, scale, model.num_shape),
        expression=rng.uniform(0, scale, model.num_expression),
        skeleton=rng.normal(0, scale, model.num_skeleton),
        skeletal_attributes=rng.normal(0, 0.05 * scale, model.num_attributes),
        pose=rng.normal(0, 0.3 * scale, (J, 3)),
        global_rotation=rng.normal(0, 0.5, 3),
        global_translation=rng.normal(0, 0.5, 3),
    ).resolved(model)


@pytest.fixture(scope="module")
def default_pair():
    path = default_model_path()
    if not path.is_file():
        pytest.skip("default body not built")
    return SpecReader(path), load_model(path)


@pytest.fixture(scope="module")
def test_pair(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "test_model.npz"
    make_test_model().save(path)
    return SpecReader(path), load_model(path, cache=False)


def _compare(reader, model, seeds, correctives):
    worst = 0.0
    for seed in seeds:
        p = random_params(model, np.random.default_rng(seed))
        ref, joints = reader.forward(p, correctives=correctives)
        out = model.forward(p, correctives=correctives)
        assert out.vertices.dtype == np.float32  # §5.10: float32 vertices
        worst = max(worst, float(np.abs(out.vertices - ref).max()))
        np.testing.assert_allclose(out.joint_positions, joints, atol=1e-9)
    assert worst <= SPEC_TOLERANCE, worst
    return worst


@pytest.mark.parametrize("correctives", [True, False])
def test_spec_reader_matches_forward_on_the_test_model(test_pair, correctives):
    _compare(*test_pair, range(4), correctives)


@pytest.mark.parametrize("correctives", [True, False])
def test_spec_reader_matches_forward_on_the_default_body(default_pair, correctives):
    _compare(*default_pair, range(3), correctives)


def test_template_skeleton_uses_zero_attributes_not_the_mean(tmp_path):
    """§5.5 (a): on a file with a non-zero skeleton_mean the inverse bind still comes from ℓ = 0;
    a reader using "all parameters zero" (ℓ = ℓ̄) would be off by centimetres."""
    model = make_test_model()
    arrays, meta = dict(model.arrays), dict(model.metadata)
    mean = np.zeros(model.num_attributes, dtype=np.float32)
    mean[[i for i, k in enumerate(model.attribute_kinds) if k == "length"]] = 0.15
    arrays["skeleton_mean"] = mean
    path = tmp_path / "mean.npz"
    from atlas_addon.core import model_format as fmt

    fmt.write_npz(path, arrays, meta)
    reader, loaded = SpecReader(path), load_model(path, cache=False)
    ref, _ = reader.forward(Params().resolved(loaded))
    assert np.abs(loaded.forward().vertices - ref).max() <= SPEC_TOLERANCE
    # the wrong reading of the old text: bind at ℓ = ℓ̄ gives the mean body's skeleton as rest
    t0, r0, s0 = reader.fk(mean.astype(np.float64), np.zeros((loaded.num_joints, 3)), np.eye(3), np.zeros(3))
    wrong = np.linalg.inv(reader.similarity(t0, r0, s0))
    assert np.abs(wrong - reader.inverse_bind).max() > 0.01
    np.testing.assert_allclose(loaded.inverse_bind, reader.inverse_bind, atol=1e-12)


def test_skin_weights_are_renormalised_on_load(tmp_path):
    """§4.1 (b): rows within 1 ± 1e-3 are accepted and renormalised, so the engine, the spec reader
    and Blender's Armature modifier (which renormalises) use the same weights."""
    model = make_test_model()
    arrays, meta = dict(model.arrays), dict(model.metadata)
    w = arrays["skin_weights"].astype(np.float64)
    arrays["skin_weights"] = (w * (1.0 + 9e-4 * np.where(np.arange(w.shape[0]) % 2, 1, -1))[:, None]).astype(np.float32)
    from atlas_addon.core import model_format as fmt

    path = tmp_path / "w.npz"
    fmt.write_npz(path, arrays, meta)
    loaded = load_model(path, cache=False)
    np.testing.assert_allclose(loaded.skin_weights.sum(axis=1), 1.0, atol=1e-6)
    reader = SpecReader(path)
    p = random_params(loaded, np.random.default_rng(3))
    ref, _ = reader.forward(p)
    assert np.abs(loaded.forward(p).vertices - ref).max() <= SPEC_TOLERANCE
    # the stored (unnormalised) weights would be visibly off, i.e. the rule matters
    stored = arrays["skin_weights"].astype(np.float64)
    assert np.abs(stored.sum(axis=1) - 1).max() > 5e-4
