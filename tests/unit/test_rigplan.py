"""Rig plan (bpy-free): bones, collections, mesh spec, bulk data, pose presets."""

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import rigplan as rp
from atlas_addon.core.model import Model
from atlas_addon.core.testing import make_test_model, mirror_params


@pytest.fixture(scope="module")
def model():
    return make_test_model()


@pytest.fixture(scope="module")
def plan(model):
    return rp.plan_rig(model)


# 77-joint default-body names (default_model_recipe.md §5), to check the classification rules
DEFAULT_NAMES = (
    [
        "root",
        "pelvis",
        "spine_01",
        "spine_02",
        "spine_03",
        "spine_04",
        "neck_01",
        "neck_02",
        "neck_03",
        "head",
        "jaw",
        "eye_l",
        "eye_r",
    ]
    + [
        f"{n}_{s}"
        for s in "lr"
        for n in [
            "clavicle",
            "scapula",
            "shoulder",
            "upperarm_twist",
            "elbow",
            "forearm_twist",
            "wrist",
            "thumb1",
            "thumb2",
            "thumb3",
            "index_meta",
            "index1",
            "index2",
            "index3",
            "middle_meta",
            "middle1",
            "middle2",
            "middle3",
            "ring_meta",
            "ring1",
            "ring2",
            "ring3",
            "pinky_meta",
            "pinky1",
            "pinky2",
            "pinky3",
        ]
    ]
    + [f"{n}_{s}" for s in "lr" for n in ["hip", "thigh_twist", "knee", "talocrural", "subtalar", "ball"]]
)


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
        assert b.collection in rp.BONE_COLLECTIONS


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


def test_collections_of_the_default_body_names():
    parents = np.zeros(len(DEFAULT_NAMES), dtype=int)
    parents[0] = -1
    regions = rp._joint_collections(DEFAULT_NAMES, parents)
    got = dict(zip(DEFAULT_NAMES, regions))
    for n in ["root", "pelvis", "spine_03", "neck_02", "head"]:
        assert got[n] == "torso", n
    for n in ["jaw", "eye_l", "eye_r"]:
        assert got[n] == "face", n
    for n in ["clavicle_l", "scapula_r", "shoulder_l", "upperarm_twist_r", "elbow_l", "forearm_twist_l", "wrist_r"]:
        assert got[n] == "arms", n
    for n in ["thumb1_l", "index_meta_r", "middle2_l", "ring3_r", "pinky_meta_l"]:
        assert got[n] == "hands", n
    for n in ["hip_l", "thigh_twist_r", "knee_l", "talocrural_r", "subtalar_l", "ball_r"]:
        assert got[n] == "legs", n
    assert sum(r == "hands" for r in regions) == 38


def test_unknown_names_inherit_parent_region():
    names = ["a", "b", "wrist_l", "c", "d"]
    parents = np.array([-1, 0, 1, 2, 3])
    assert rp._joint_collections(names, parents) == ["torso", "torso", "arms", "arms", "arms"]


@pytest.mark.parametrize(
    "name,side",
    [
        ("wrist_l", "L"),
        ("hip_r", "R"),
        ("l_uparm", "L"),
        ("Hand.R", "R"),
        ("spine_01", ""),
        ("browDownLeft", "L"),
        ("pelvis", ""),
    ],
)
def test_joint_side(name, side):
    assert rp.joint_side(name) == side


@pytest.mark.parametrize(
    "name,group",
    [
        ("browDownLeft", "brows"),
        ("browInnerUp", "brows"),
        ("eyeBlinkLeft", "eyes"),
        ("eyeLookInRight", "eyes"),
        ("eyeWideLeft", "eyes"),
        ("jawOpen", "jaw"),
        ("jawForward", "jaw"),
        ("mouthSmileLeft", "mouth"),
        ("mouthClose", "mouth"),
        ("cheekPuff", "cheeks/nose"),
        ("noseSneerLeft", "cheeks/nose"),
        ("tongueOut", "tongue"),
        ("smileLeft", "mouth"),
        ("something", "other"),
    ],
)
def test_expression_groups(name, group):
    assert rp.expression_group(name) == group


def test_mesh_spec(model, plan):
    mesh = plan.mesh
    assert mesh.vertex_groups == tuple(model.joint_names)
    kinds = [k.kind for k in mesh.shape_keys]
    assert kinds == ["basis"] + ["shape"] * model.num_shape + ["expression"] * model.num_expression + ["corrective"]
    names = [k.name for k in mesh.shape_keys]
    assert len(set(names)) == len(names)
    assert names[0] == rp.BASIS_KEY and names[-1] == rp.CORRECTIVE_KEY
    for k in mesh.shape_keys:
        if k.kind == "shape":
            assert (k.slider_min, k.slider_max) == rp.SHAPE_RANGE and k.slider_min <= -5 and k.slider_max >= 5
        if k.kind == "expression":
            assert (k.slider_min, k.slider_max) == rp.EXPRESSION_RANGE and k.slider_min < 0 and k.slider_max > 1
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
    assert names.count(rp.BASIS_KEY) == 1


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


def _segment_dirs(model, pose, chain, params=None):
    p = (params or Params()).resolved(model)
    p.pose = pose
    st = model.skeleton(p)
    t = st.translations
    up = t[chain.lower] - t[chain.upper]
    lo = t[chain.hand] - t[chain.lower]
    return up / np.linalg.norm(up), lo / np.linalg.norm(lo)


@pytest.mark.parametrize(
    "params", [None, Params(skeleton=[1.5, -1.0, 0.5], skeletal_attributes=np.linspace(-0.2, 0.2, 20))]
)
def test_t_and_a_pose(model, params):
    chains = rp.arm_chains(model)
    assert [c.side for c in chains] == ["L", "R"]
    for kind, angle in (("T_POSE", 0.0), ("A_POSE", 45.0)):
        pose = rp.pose_preset(model, params, kind)
        assert pose.shape == (model.num_joints, 3)
        for c in chains:
            sign = 1.0 if c.side == "L" else -1.0
            want = np.array([sign * np.cos(np.radians(angle)), 0.0, -np.sin(np.radians(angle))])
            for d in _segment_dirs(model, pose, c, params):
                np.testing.assert_allclose(d, want, atol=1e-9)
        # only arm joints rotate
        arm = {j for c in chains for j in (c.upper, c.lower, c.hand)}
        others = [j for j in range(model.num_joints) if j not in arm]
        assert np.all(pose[others] == 0.0)
    assert np.all(rp.pose_preset(model, params, "REST") == 0.0)


def test_pose_presets_are_mirror_symmetric(model):
    for kind in rp.POSE_PRESETS[:3]:
        pose = rp.pose_preset(model, None, kind)
        mirrored = mirror_params(model, Params(pose=pose)).pose
        np.testing.assert_allclose(mirrored, pose, atol=1e-9)


def test_demo_pose_and_unknown_kind(model):
    pose = rp.pose_preset(model, None, "demo")
    assert np.abs(pose).max() > 0.1
    with pytest.raises(ValueError):
        rp.pose_preset(model, None, "SIT")


def test_plan_and_poses_on_every_model(any_model):
    m = any_model
    plan = rp.plan_rig(m)
    assert [b.name for b in plan.bones] == m.joint_names
    for b in plan.bones:
        np.testing.assert_allclose(b.matrix, m.joint_rest_matrices[b.index], atol=1e-12)
        assert rp.MIN_BONE_LENGTH <= b.length < 1.5
    counts = {c: sum(b.collection == c for b in plan.bones) for c in rp.BONE_COLLECTIONS}
    assert counts["torso"] and counts["arms"] and counts["legs"]
    chains = rp.arm_chains(m)
    assert [c.side for c in chains] == ["L", "R"]
    pose = rp.pose_preset(m, None, "T_POSE")
    st = m.skeleton(Params(pose=pose))
    for c in chains:
        d = st.translations[c.hand] - st.translations[c.lower]
        assert abs(d[2]) < 1e-9 and abs(d[1]) < 1e-9
    names = [k.name for k in plan.mesh.shape_keys]
    assert len(names) == len(set(names)) == 2 + m.num_shape + m.num_expression
