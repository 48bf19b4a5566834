"""Behaviour of the numpy ATLAS engine on the synthetic test model and hand-made rigs."""

import json

import numpy as np
import pytest

from atlas_addon.core import DefaultModelMissingError, Model, Params, ParamsError, load_model
from atlas_addon.core import model as model_mod
from atlas_addon.core import model_format as fmt
from atlas_addon.core.rotation import (
    axis_angle_to_matrix,
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    matrix_to_quat_xyzw,
    quat_xyzw_to_matrix,
    rot6d,
    rot6d_feature,
)
from atlas_addon.core.testing import make_test_model, mirror_params


@pytest.fixture(scope="module")
def model():
    return make_test_model()


def random_params(model, rng, pose_scale=0.5, attrs=0.1):
    return Params(
        shape=rng.normal(size=model.num_shape),
        expression=rng.uniform(0, 1, model.num_expression),
        skeleton=rng.normal(size=model.num_skeleton),
        skeletal_attributes=rng.normal(0, attrs, model.num_attributes),
        pose=rng.normal(0, pose_scale, (model.num_joints, 3)),
        global_rotation=rng.normal(0, 1, 3),
        global_translation=rng.normal(0, 1, 3),
    )


def descendants(model, j):
    out = {j}
    for k in range(model.num_joints):
        if model.joint_parents[k] in out:
            out.add(k)
    return sorted(out)


# ---------------------------------------------------------------- rotations
def test_euler_xyz_is_rz_ry_rx_and_round_trips():
    rng = np.random.default_rng(0)
    e = rng.uniform(-1.4, 1.4, (50, 3))
    ex, ey, ez = (axis_angle_to_matrix(np.eye(3)[i], e[:, i]) for i in range(3))
    assert np.allclose(euler_xyz_to_matrix(e), ez @ ey @ ex, atol=1e-12)
    assert np.allclose(matrix_to_euler_xyz(euler_xyz_to_matrix(e)), e, atol=1e-9)
    r = euler_xyz_to_matrix(e)
    assert np.allclose(quat_xyzw_to_matrix(matrix_to_quat_xyzw(r)), r, atol=1e-12)
    assert np.allclose(rot6d_feature(e), rot6d(r) - rot6d(np.eye(3)), atol=1e-12)
    assert np.all(rot6d_feature(np.zeros(3)) == 0.0)


def test_quaternion_convention_is_xyzw():
    q = np.array([np.sin(np.pi / 4), 0, 0, np.cos(np.pi / 4)])  # 90 degrees about x
    assert np.allclose(quat_xyzw_to_matrix(q) @ [0, 1, 0], [0, 0, 1], atol=1e-12)


# ---------------------------------------------------------------- basic forward
def test_zero_params_give_the_template(model):
    out = model.forward(Params())
    assert np.abs(out.vertices - model.template).max() < 1e-6
    assert np.allclose(out.joint_matrices, model.joint_rest_matrices, atol=1e-12)
    assert out.correctives is not None and np.all(out.correctives == 0.0)


def test_public_api_surface(model):
    assert model.template.shape == (model.num_vertices, 3)
    assert model.faces.shape[1] == 3 and model.faces.max() < model.num_vertices
    assert len(model.joint_names) == model.num_joints == model.joint_parents.size
    assert len(model.attribute_names) == len(model.attribute_kinds) == model.num_attributes
    assert set(model.attribute_kinds) == {"scale", "length"}
    assert (model.num_shape, model.num_expression, model.num_skeleton) == (4, 3, 3)
    out = model.forward(Params(pose=np.zeros((model.num_joints, 3))), correctives=False)
    assert out.vertices.shape == (model.num_vertices, 3) and out.vertices.dtype == np.float32
    assert out.joint_matrices.shape == (model.num_joints, 4, 4)
    assert out.keypoints.shape == (model.num_keypoints, 3)
    assert out.correctives is None
    assert set(model.presets) == {"tall", "short"}
    p = model.sample_params(3)
    assert p.skeleton.size == model.num_skeleton and p.shape.size == model.num_shape
    assert model.sample_params(3).allclose(p)


def test_forward_is_deterministic(model):
    p = random_params(model, np.random.default_rng(4))
    a, b = model.forward(p), model.forward(p)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.joint_matrices, b.joint_matrices)
    c = make_test_model().forward(p)
    assert np.array_equal(a.vertices, c.vertices)


def test_surface_parameters_never_move_joints(model):
    rng = np.random.default_rng(1)
    for _ in range(5):
        p = random_params(model, rng)
        q = p.copy()
        q.shape = rng.normal(0, 3, model.num_shape)
        q.expression = rng.uniform(-1, 2, model.num_expression)
        a, b = model.forward(p), model.forward(q)
        assert np.array_equal(a.joint_matrices, b.joint_matrices)
        assert not np.allclose(a.vertices, b.vertices)


def test_fk_matches_naive_product_of_local_similarity_matrices(model):
    """Paper eq. 7: T_j = prod over the chain of [2^σ R(θ) R(θ̄) | t t_e + t̄]."""
    rng = np.random.default_rng(2)
    p = random_params(model, rng).resolved(model)
    ell = model.skeletal_attributes(p)
    dt, log2s = model.local_skeleton(ell)
    g = np.eye(4)
    g[:3, :3] = euler_xyz_to_matrix(p.global_rotation)
    g[:3, 3] = p.global_translation
    world = []
    for j in range(model.num_joints):
        local = np.eye(4)
        local[:3, :3] = 2.0 ** log2s[j] * (model.prerotation_matrices[j] @ euler_xyz_to_matrix(p.pose[j]))
        local[:3, 3] = model.joint_offsets[j] + dt[j]
        parent = g if model.joint_parents[j] < 0 else world[model.joint_parents[j]]
        world.append(parent @ local)
    assert np.allclose(model.forward(p).joint_matrices, np.array(world), atol=1e-12)


def test_lbs_matches_per_vertex_reference(model):
    rng = np.random.default_rng(3)
    p = random_params(model, rng)
    out = model.forward(p)
    skin = out.joint_matrices @ model.inverse_bind
    x = np.c_[out.rest_vertices.astype(np.float64), np.ones(model.num_vertices)]
    ref = np.zeros((model.num_vertices, 3))
    for k in range(model.skin_indices.shape[1]):
        ref += model.skin_weights[:, k, None] * np.einsum("vij,vj->vi", skin[model.skin_indices[:, k]], x)[:, :3]
    assert np.abs(out.vertices - ref).max() < 2e-6


def test_skin_weights_partition_unity(model):
    assert np.allclose(model.skin_weights.sum(axis=1), 1.0, atol=1e-6)
    # a global rigid motion moves every vertex rigidly (only true if weights sum to one)
    rot = np.array([0.3, -0.7, 1.1])
    out = model.forward(Params(global_rotation=rot, global_translation=[0.5, -2.0, 0.25]), correctives=False)
    ref = model.template.astype(np.float64) @ euler_xyz_to_matrix(rot).T + [0.5, -2.0, 0.25]
    assert np.abs(out.vertices - ref).max() < 2e-6


def test_scale_attribute_scales_exactly_its_subtree(model):
    for name in ("scale_hand_l", "scale_head", "scale_body"):
        a = model.attribute_index(name)
        j = int(np.nonzero(model.attribute_scale[:, a])[0][0])
        sub = descendants(model, j)
        ell = np.zeros(model.num_attributes)
        ell[a] = 0.5
        state0 = model.skeleton(Params())
        state1 = model.skeleton(Params(skeletal_attributes=ell))
        s = 2.0**0.5
        others = [k for k in range(model.num_joints) if k not in sub]
        assert np.array_equal(state0.translations[others], state1.translations[others])
        rel0 = state0.translations[sub] - state0.translations[j]
        rel1 = state1.translations[sub] - state1.translations[j]
        assert np.allclose(rel1, s * rel0, atol=1e-12)
        assert np.allclose(state1.scales[sub], s) and np.allclose(state1.scales[others], 1.0)
        # vertices driven only by the subtree scale about the joint
        only = np.isin(model.skin_indices, sub) | (model.skin_weights == 0)
        inside = np.all(only, axis=1)
        out = model.forward(Params(skeletal_attributes=ell))
        centre = state0.translations[j]
        assert np.allclose(out.vertices[inside] - centre, s * (model.template[inside] - centre), atol=2e-6)
        untouched = ~np.any(np.isin(model.skin_indices, sub) & (model.skin_weights > 0), axis=1)
        if untouched.any():
            assert np.abs(out.vertices[untouched] - model.template[untouched]).max() < 1e-6


def test_length_attribute_moves_exactly_its_joint_and_descendants(model):
    for name in ("length_upperarm_l", "length_spine", "length_lowerleg_r"):
        a = model.attribute_index(name)
        j = int(np.nonzero(np.abs(model.attribute_translation[:, a].reshape(-1, 3)).sum(1))[0][0])
        sub = descendants(model, j)
        ell = np.zeros(model.num_attributes)
        ell[a] = 0.2
        s0 = model.skeleton(Params())
        s1 = model.skeleton(Params(skeletal_attributes=ell))
        parent = model.joint_parents[j]
        move = 0.2 * s0.rotations[parent] @ model.joint_offsets[j]  # fraction of the rest bone
        others = [k for k in range(model.num_joints) if k not in sub]
        assert np.array_equal(s0.translations[others], s1.translations[others])
        assert np.allclose(s1.translations[sub] - s0.translations[sub], move, atol=1e-12)
        assert np.allclose(s1.rotations, s0.rotations, atol=1e-15)
        # bone length grew by exactly 20 %
        bone0 = np.linalg.norm(s0.translations[j] - s0.translations[parent])
        bone1 = np.linalg.norm(s1.translations[j] - s1.translations[parent])
        assert np.isclose(bone1, 1.2 * bone0)


def test_skeleton_latents_combine_with_direct_attributes(model):
    rng = np.random.default_rng(5)
    k = rng.normal(size=model.num_skeleton)
    d = rng.normal(0, 0.1, model.num_attributes)
    ell = model.skeletal_attributes(Params(skeleton=k, skeletal_attributes=d))
    assert np.allclose(ell, model.skeleton_mean + k @ model.skeleton_basis + d)
    a = model.skeleton(Params(skeleton=k, skeletal_attributes=d))
    b = model.skeleton(Params(skeletal_attributes=ell))
    assert np.allclose(a.matrices, b.matrices, atol=1e-12)


def test_mirror_symmetric_inputs_give_mirror_symmetric_outputs(model):
    vm, jm, _ = model.mirror()
    flip = np.array([-1.0, 1.0, 1.0])
    rng = np.random.default_rng(6)
    for _ in range(5):
        p = random_params(model, rng).resolved(model)
        p.expression[:] = [0.7, 0.4, 0.4]  # the smile pair is mirror symmetric when equal
        a = model.forward(p)
        b = model.forward(mirror_params(model, p))
        assert np.abs(b.vertices[vm] * flip - a.vertices).max() < 1e-6
        assert np.abs(b.joint_positions[jm] * flip - a.joint_positions).max() < 1e-9
        assert np.abs(b.correctives[vm] * flip - a.correctives).max() < 1e-7


def test_keypoints_are_the_regressor_applied_to_vertices_and_joints(model):
    out = model.forward(random_params(model, np.random.default_rng(7)))
    i = model.keypoint_names.index("wrist_l")
    assert np.allclose(out.keypoints[i], out.joint_positions[model.joint_index("wrist_l")])
    k = model.keypoint_regressor
    assert np.allclose(
        out.keypoints, k[:, : model.num_vertices] @ out.vertices + k[:, model.num_vertices :] @ out.joint_positions
    )


def test_end_sites_follow_their_joint(model):
    state = model.skeleton(Params())
    ends = model.end_site_positions(state)
    assert np.allclose(ends[model.end_site_names.index("head_end")], [0, 0, 1.84], atol=1e-9)


# ---------------------------------------------------------------- params
def test_params_padding_and_errors(model):
    p = Params(shape=[1.0]).resolved(model)
    assert p.shape.tolist() == [1.0, 0.0, 0.0, 0.0]
    assert p.pose.shape == (model.num_joints, 3)
    with pytest.raises(ParamsError):
        Params(shape=np.ones(model.num_shape + 1)).resolved(model)
    with pytest.raises(ParamsError):
        Params(pose=np.zeros((2, 2)))
    q = Params.from_dict(json.loads(json.dumps(random_params(model, np.random.default_rng(8)).to_dict())))
    assert q.stable_hash() == Params.from_dict(q.to_dict()).stable_hash()
    with pytest.raises(ParamsError):
        Params.from_dict({"betas": [1.0]})


# ---------------------------------------------------------------- correctives
def test_incremental_correctives_equal_full_evaluation(model):
    net = model.correctives
    state = net.new_state()
    rng = np.random.default_rng(9)
    pose = np.zeros((model.num_joints, 3))
    for _ in range(40):
        j = int(rng.integers(1, model.num_joints))
        pose[j] = rng.normal(0, 0.6, 3)
        state.update(pose)
        assert state.last_groups_recomputed == len(net.groups_of_input[int(np.nonzero(net.feature_joints == j)[0][0])])
        assert np.abs(state.delta - net.evaluate(pose)).max() < 1e-6
    assert not state.update(pose)  # nothing changed: no work
    assert state.last_groups_recomputed == 0
    state.update(np.zeros_like(pose))
    assert np.all(state.delta == 0.0)  # exactly zero at rest


def test_corrective_groups_write_only_their_vertices(model):
    net = model.correctives
    j = model.joint_index("elbow_l")
    pose = np.zeros((model.num_joints, 3))
    pose[j, 0] = 1.2
    delta = net.evaluate(pose)
    fpos = int(np.nonzero(net.feature_joints == j)[0][0])
    allowed = np.unique(np.concatenate([net.groups[g].vertices for g in net.groups_of_input[fpos]]))
    outside = np.setdiff1d(np.arange(model.num_vertices), allowed)
    assert np.all(delta[outside] == 0.0)
    assert np.abs(delta[allowed]).max() > 1e-4


def test_mhr_style_single_dense_group_is_supported():
    """One group holding every hidden unit and every vertex (the MHR/ATLAS release layout)."""
    base = make_test_model(ring=8, rings_per_tube=3, correctives=False)
    rng = np.random.default_rng(10)
    V, F, H = base.num_vertices, base.num_joints - 2, 12
    rows = np.repeat(np.arange(H), 6 * F)
    cols = np.tile(np.arange(6 * F), H)
    w1 = rng.normal(0, 1, rows.size)
    w2 = rng.normal(0, 1e-3, (H, V, 3))
    arrays = dict(base.arrays)
    arrays.update(
        {
            "corrective_feature_joints": np.arange(2, base.num_joints, dtype=np.int32),
            "corrective_layer1_indices": np.array([rows, cols], dtype=np.int32),
            "corrective_layer1_weights": w1.astype(np.float32),
            "corrective_layer1_bias": np.zeros(H, dtype=np.float32),
            "corrective_group_hidden_offsets": np.array([0, H], dtype=np.int32),
            "corrective_group_vertex_offsets": np.array([0, V], dtype=np.int32),
            "corrective_group_vertices": np.arange(V, dtype=np.int32),
            "corrective_group_weights": w2.astype(np.float32).reshape(-1),
        }
    )
    m = Model.from_arrays(arrays, base.metadata)
    pose = rng.normal(0, 0.5, (m.num_joints, 3))
    f = rot6d_feature(pose[2:]).reshape(-1)
    dense = np.zeros((H, 6 * F))
    dense[rows, cols] = w1.astype(np.float32)
    h = np.maximum(dense @ f, 0)
    ref = (h @ w2.astype(np.float32).reshape(H, -1)).reshape(V, 3)
    assert np.abs(m.correctives.evaluate(pose) - ref).max() < 1e-6


# ---------------------------------------------------------------- files
def test_save_and_load_round_trip(tmp_path, model):
    path = tmp_path / "m.npz"
    model.save(path)
    loaded = load_model(path)
    assert loaded.joint_names == model.joint_names
    p = random_params(model, np.random.default_rng(11))
    assert np.array_equal(loaded.forward(p).vertices, model.forward(p).vertices)
    assert load_model(path) is loaded  # cached
    path2 = tmp_path / "m2.npz"
    model.save(path2)
    assert path.read_bytes() == path2.read_bytes()  # deterministic writer


def test_missing_default_model_gives_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setattr(model_mod, "default_model_path", lambda: tmp_path / "nope.npz")
    with pytest.raises(DefaultModelMissingError, match="default model"):
        load_model()


def test_mhr_synthetic_rig_unit_test():
    """The MHR-v1 torch rig unit test (notes §7) expressed in our format."""
    arrays = {
        "template": np.array([[0, 0, 0], [2, 0, 0]], dtype=np.float32),
        "faces": np.array([[0, 1, 1]], dtype=np.int32),
        "joint_parents": np.array([-1, 0], dtype=np.int32),
        "joint_offsets": np.array([[0, 0, 0], [1, 0, 0]], dtype=np.float64),
        "joint_prerotations": np.array([[0, 0, 0, 1], [0, 0, 0, 1]], dtype=np.float64),
        "skin_indices": np.array([[0], [1]], dtype=np.int32),
        "skin_weights": np.ones((2, 1), dtype=np.float32),
        "shape_basis": np.array([[[0, 1, 0], [0, 2, 0]]], dtype=np.float32),
        "skeleton_mean": np.zeros(1, dtype=np.float32),
        "skeleton_basis": np.zeros((0, 1), dtype=np.float32),
        "attribute_translation_joints": np.array([0], dtype=np.int32),
        "attribute_translation_attributes": np.array([0], dtype=np.int32),
        "attribute_translation_vectors": np.array([[1, 0, 0]], dtype=np.float32),
        "attribute_scale_joints": np.zeros(0, dtype=np.int32),
        "attribute_scale_attributes": np.zeros(0, dtype=np.int32),
        "attribute_scale_weights": np.zeros(0, dtype=np.float32),
    }
    meta = {
        "format": fmt.FORMAT_NAME,
        "format_version": 1,
        "name": "mhr-unit",
        "units": "m",
        "axes": {"up": "+Z", "forward": "-Y"},
        "license": "CC0-1.0",
        "joint_names": ["a", "b"],
        "attribute_names": ["tx"],
        "attribute_kinds": ["length"],
    }
    m = Model.from_arrays(arrays, meta)
    assert np.allclose(m.inverse_bind[:, :3, 3], [[0, 0, 0], [-1, 0, 0]])
    out = m.forward(Params(shape=[0.5], skeletal_attributes=[1.0]))
    assert np.allclose(out.joint_positions, [[1, 0, 0], [2, 0, 0]])
    assert np.allclose(out.vertices, [[1, 0.5, 0], [3, 1, 0]])


def test_corrective_state_accepts_rotation_matrices(model):
    net = model.correctives
    rng = np.random.default_rng(12)
    pose = rng.normal(0, 0.5, (model.num_joints, 3))
    a, b = net.new_state(), net.new_state()
    a.update(pose)
    b.update(rotations=euler_xyz_to_matrix(pose))
    assert np.abs(a.delta - b.delta).max() < 1e-9


def test_lod_mapping_and_hand_pca(model):
    out = model.forward(Params(pose=np.full((model.num_joints, 3), 0.1)))
    lod = model.lod_vertices("half", out.vertices)
    _, idx, _ = model.lod("half")
    assert np.allclose(lod, out.vertices[idx[:, 0]])
    arrays = dict(model.arrays)
    arrays.update(
        {
            "hand_pca_left_joints": np.array([8], np.int32),
            "hand_pca_left_mean": np.array([0.1, 0, 0]),
            "hand_pca_left_components": np.array([[0, 1.0, 0]]),
        }
    )
    m = Model.from_arrays(arrays, model.metadata)
    p = m.apply_hand_pca(Params(), "left", [0.5])
    assert np.allclose(p.pose[8], [0.1, 0.5, 0])


def test_batched_evaluation_equals_per_group_and_incremental_batched_path(model):
    net = model.correctives
    rng = np.random.default_rng(13)
    state = net.new_state()
    for _ in range(6):
        pose = rng.normal(0, 0.6, (model.num_joints, 3))  # every joint changes: batched path
        assert np.abs(net.evaluate(pose) - net.evaluate_per_group(pose)).max() < 1e-6
        state.update(pose)
        assert state.last_groups_recomputed == net.num_groups
        assert np.abs(state.delta - net.evaluate(pose)).max() < 1e-6
        pose[3] += 0.1  # then a single joint: per-group path on top of the batched state
        state.update(pose)
        assert np.abs(state.delta - net.evaluate(pose)).max() < 1e-6
    state.update(np.zeros((model.num_joints, 3)))
    assert np.all(state.delta == 0.0)
