"""Rig plan (bpy-free): bones, collections, mesh spec, bulk data (and, on every model, the poses on it)."""

import numpy as np
import pytest

from atlas_addon.core import Params, naming, posing, ranges
from atlas_addon.core import rigplan as rp
from atlas_addon.core.model import Model
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


@pytest.fixture(scope="module")
def plan(model):
    return rp.plan_rig(model)


def test_bones_mirror_the_joints(model, plan):
    assert [b.name for b in plan.bones] == model.joint_names
    for b in plan.bones:
        p = int(model.joint_parents[b.index])
        assert b.parent == (model.joint_names[p] if p >= 0 else None)
        assert b.parent_index == p
        np.testing.assert_allclose(b.matrix, model.joint_rest_matrices[b.index], atol=1e-12)
        r = b.matrix[:3, :3]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)  # rotation, no scale
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(b.tail - b.head, b.length * r[:, 1], atol=1e-12)  # bone +Y = joint +Y
        assert b.length >= rp.MIN_BONE_LENGTH
        assert not b.use_connect and b.inherit_scale == "FULL" and b.rotation_mode == "XYZ"
        assert b.collection in naming.BONE_COLLECTIONS


def test_lengths_reach_main_child_or_end_site(model, plan):
    pos = model.joint_rest_matrices[:, :3, 3]
    by_name = {b.name: b for b in plan.bones}
    # tail of the elbow bone is the wrist joint; of the wrist bone the hand end site
    np.testing.assert_allclose(by_name["elbow_l"].tail, pos[model.joint_index("wrist_l")], atol=1e-9)
    state = model.skeleton(Params())
    ends = model.end_site_positions(state)
    np.testing.assert_allclose(by_name["wrist_l"].tail, ends[model.end_site_names.index("hand_l_end")], atol=1e-9)
    assert by_name["head"].length_from == "head_end"


def test_leaf_without_end_site_gets_a_fraction_of_its_parent():
    m = make_test_model()
    arrays = {k: v for k, v in m.arrays.items() if not k.startswith("end_site")}
    meta = dict(m.metadata)
    meta.pop("end_site_names")
    m2 = Model.from_arrays(arrays, meta)
    bones = {b.name: b for b in rp.plan_bones(m2)}
    wrist = bones["wrist_l"]
    assert wrist.length_from == "leaf"
    lo, hi = rp.LEAF_LENGTH_RANGE
    assert wrist.length == pytest.approx(np.clip(rp.LEAF_LENGTH_FRACTION * bones["elbow_l"].length, lo, hi))


def test_mesh_spec(model, plan):
    mesh = plan.mesh
    assert mesh.vertex_groups == tuple(model.joint_names)
    kinds = [k.kind for k in mesh.shape_keys]
    assert kinds == ["basis"] + ["shape"] * model.num_shape + ["expression"] * model.num_expression + ["corrective"]
    names = [k.name for k in mesh.shape_keys]
    assert len(set(names)) == len(names)
    assert names[0] == naming.BASIS_KEY and names[-1] == naming.CORRECTIVE_KEY
    for k in mesh.shape_keys:
        if k.kind == "shape":
            assert (k.slider_min, k.slider_max) == ranges.SHAPE_RANGE and k.slider_min <= -5 and k.slider_max >= 5
        if k.kind == "expression":
            assert (k.slider_min, k.slider_max) == ranges.EXPRESSION_RANGE and k.slider_min < 0 and k.slider_max > 1
    corr = mesh.shape_keys[-1]
    assert corr.value == 1.0 and corr.lock_shape
    assert mesh.polygon_kind == "polygons" and mesh.has_uvs and mesh.smooth
    (mod,) = mesh.modifiers
    assert mod.type == "ARMATURE" and mod.settings["use_deform_preserve_volume"] is False
    assert mod.settings["use_vertex_groups"] and not mod.settings["use_bone_envelopes"]
    assert mesh.key("expression", 0).name == "jawOpen"


def test_shape_names_colliding_with_expressions_are_made_unique():
    m = make_test_model()
    meta = dict(m.metadata)
    meta["shape_names"] = ["jawOpen", "Basis", "b", "c"]
    m2 = Model.from_arrays(dict(m.arrays), meta)
    names = [k.name for k in rp.plan_mesh(m2).shape_keys]
    assert len(set(names)) == len(names)
    assert names.count(naming.BASIS_KEY) == 1


def test_bulk_data(model, plan):
    sizes, corners, uvs = rp.mesh_topology(model)
    assert sizes.sum() == corners.size == uvs.shape[0]
    for k in plan.mesh.shape_keys:
        x = rp.shape_key_coordinates(model, k)
        assert x.dtype == np.float32 and x.shape == (model.num_vertices, 3)
        if k.kind == "shape":
            np.testing.assert_allclose(x - model.template, model.shape_basis[k.index], atol=1e-6)
        elif k.kind == "expression":
            verts, deltas = model.expression_delta(k.index)
            d = np.zeros_like(x)
            d[verts] = deltas
            np.testing.assert_allclose(x - model.template, d, atol=1e-6)
        else:
            np.testing.assert_array_equal(x, model.template)
    dense = np.zeros((model.num_vertices, model.num_joints), dtype=np.float32)
    for j, (v, w) in enumerate(rp.vertex_group_weights(model)):
        assert np.all(w > 0)
        dense[v, j] = w
    np.testing.assert_array_equal(dense, model.dense_skin_weights)


def test_fingerprint_stable_and_sensitive(model):
    a = rp.rig_fingerprint(model)
    assert a == rp.rig_fingerprint(make_test_model())
    assert a != rp.rig_fingerprint(make_test_model(num_skeleton=4))


def test_param_layout(model, plan):
    lay = plan.layout
    assert len(lay.shape_names) == model.num_shape and len(lay.latent_names) == model.num_skeleton
    assert lay.attribute_names == tuple(model.attribute_names)
    assert len(lay.attribute_groups) == model.num_attributes
    assert lay.has_correctives is True
    assert lay.expression_group_names() == ["jaw", "mouth"]
    assert lay.preset_names == ("tall", "short")


def test_plan_and_poses_on_every_model(any_model):
    m = any_model
    plan = rp.plan_rig(m)
    assert [b.name for b in plan.bones] == m.joint_names
    for b in plan.bones:
        np.testing.assert_allclose(b.matrix, m.joint_rest_matrices[b.index], atol=1e-12)
        assert rp.MIN_BONE_LENGTH <= b.length < 1.5
    counts = {c: sum(b.collection == c for b in plan.bones) for c in naming.BONE_COLLECTIONS}
    assert counts["torso"] and counts["arms"] and counts["legs"]
    chains = posing.arm_chains(m)
    assert [c.side for c in chains] == ["L", "R"]
    pose = posing.pose_preset(m, None, "T_POSE")
    st = m.skeleton(Params(pose=pose))
    for c in chains:
        d = st.translations[c.hand] - st.translations[c.lower]
        assert abs(d[2]) < 1e-9 and abs(d[1]) < 1e-9
    names = [k.name for k in plan.mesh.shape_keys]
    assert len(names) == len(set(names)) == 2 + m.num_shape + m.num_expression
