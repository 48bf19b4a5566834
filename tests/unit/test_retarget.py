"""core/retarget.py: name maps as data, axis detection, rest alignment, world-space transfer, root
scaling, resampling (no Blender: sources are BVH files written by tests/unit/bvh_helpers.py)."""

import json

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import bvh as B
from atlas_addon.core import retarget as R
from atlas_addon.core.errors import BvhMappingError, JointMapError
from atlas_addon.core.motion_testing import tposed_source
from atlas_addon.core.rotation import euler_xyz_to_matrix, matrix_to_euler_xyz
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


def _angle(a, b):
    c = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def make_source(model, path, **kw):
    src = tposed_source(model, path, **kw)
    return src.reference, src.joints, src.children


def _retarget(model, path, params=None, **kw):
    b = B.read_bvh(path)
    res = R.resolve_auto(b.names, model.joint_names, kw.pop("jmap", None))
    rot, pos = B.bvh_forward(b)
    plan = R.plan_retarget(model, params, R.SourceSkeleton.from_bvh(b), res, first_frame_positions=pos[0], **kw)
    return plan, R.retarget(plan, rot, pos)


def _posed(model, out, params=None):
    p = (params or Params()).resolved(model)
    out_states = []
    for f in range(out.pose.shape[0]):
        q = p.copy()
        q.pose = out.pose[f]
        q.global_translation = out.root_offset[f]
        out_states.append(model.skeleton(q).translations)
    return np.stack(out_states)


def test_tposed_yup_centimetre_source_reproduces_limb_directions(model, tmp_path):
    ref, tj, kids = make_source(model, tmp_path / "cmu.bvh", twist=0.3)
    plan, out = _retarget(model, tmp_path / "cmu.bvh")
    assert plan.resolution.map_name == "cmu" and plan.resolution.unmapped_target == ["root"]
    np.testing.assert_array_equal(plan.axes, R.Y_UP)
    assert plan.unit == pytest.approx(0.01) and plan.leg_ratio == pytest.approx(0.01, rel=1e-5)
    got = _posed(model, out)
    for i, j in enumerate(tj):
        if kids[i]:
            c = tj[kids[i][0]]
            assert _angle(got[:, c] - got[:, j], ref[:, c] - ref[:, j]).max() < 1e-3
    np.testing.assert_allclose(got[:, model.joint_index("pelvis")], ref[:, model.joint_index("pelvis")], atol=1e-5)
    assert np.all(out.pose[:, 0] == 0)  # the unmapped root stays at rest
    # rest alignment is needed: the T-pose arms differ from the ATLAS rest by tens of degrees
    sh = model.joint_index("shoulder_l")
    assert np.degrees(np.arccos((np.trace(plan.alignment[sh]) - 1) / 2)) > 10


def test_zup_source_and_rates(model, tmp_path):
    make_source(model, tmp_path / "z.bvh", axes=R.Z_UP, scale=1.0, frames=9)
    plan, _ = _retarget(model, tmp_path / "z.bvh")
    np.testing.assert_array_equal(plan.axes, np.eye(3))
    # explicit axes override detection
    plan_y, _ = _retarget(model, tmp_path / "z.bvh", axes="Y")
    np.testing.assert_array_equal(plan_y.axes, R.Y_UP)


def test_root_motion_scales_with_leg_length(model, tmp_path):
    shift = np.stack([[0.3 * f, 0.1 * f, 0.0] for f in range(6)])
    ref, _, _ = make_source(model, tmp_path / "walk.bvh", root_shift=shift)
    pel = model.joint_index("pelvis")
    long_legs = Params(skeletal_attributes=np.full(model.num_attributes, 0.25))
    plan_a, out_a = _retarget(model, tmp_path / "walk.bvh")
    plan_b, out_b = _retarget(model, tmp_path / "walk.bvh", params=long_legs)
    assert plan_b.target_leg > plan_a.target_leg * 1.05
    ratio = plan_b.target_leg / plan_a.target_leg
    da = _posed(model, out_a)[:, pel] - _posed(model, out_a)[0, pel]
    db = _posed(model, out_b, long_legs)[:, pel] - _posed(model, out_b, long_legs)[0, pel]
    np.testing.assert_allclose(db, ratio * da, atol=1e-6)
    np.testing.assert_allclose(da, ref[:, pel] - ref[0, pel], atol=1e-5)
    # without scaling the root only changes units (cm -> m)
    plan_c, out_c = _retarget(model, tmp_path / "walk.bvh", params=long_legs, scale_root=False)
    dc = _posed(model, out_c, long_legs)[:, pel] - _posed(model, out_c, long_legs)[0, pel]
    np.testing.assert_allclose(dc, da, atol=1e-6)
    assert plan_c.position_scale == pytest.approx(0.01)


def test_identity_map_is_exact_for_the_same_skeleton(model, tmp_path):
    """Source = the model itself (rest = template, Z up, metres): joint rotations come back exactly."""
    rng = np.random.default_rng(3)
    poses = rng.normal(0, 0.4, (5, model.num_joints, 3))
    states = [model.skeleton(Params(pose=poses[f])) for f in range(5)]
    rot = np.stack([s.rotations @ np.swapaxes(model.rest.rotations, -1, -2) for s in states])
    pos = np.stack([s.translations for s in states])
    src = R.SourceSkeleton(list(model.joint_names), model.joint_parents, model.rest.translations, [None] * 18)
    res = R.resolve_auto(src.names, model.joint_names)
    assert res.map_name == "atlas" and len(res.pairs) == model.num_joints
    plan = R.plan_retarget(model, None, src, res, first_frame_positions=pos[0])
    np.testing.assert_allclose(plan.alignment, np.broadcast_to(np.eye(3), plan.alignment.shape), atol=1e-12)
    out = R.retarget(plan, rot, pos)
    np.testing.assert_allclose(euler_xyz_to_matrix(out.pose), euler_xyz_to_matrix(poses), atol=1e-9)


def test_maps_builtin_json_namespaces_and_auto_choice(model, tmp_path):
    maps = R.builtin_maps()
    assert set(maps) == {"atlas", "cmu", "mixamo"}
    assert maps["cmu"].joints["shoulder_r"] == ("RightArm", "rhumerus", "rShldr")
    assert maps["mixamo"].joints["index_02_r"] == ("RightHandIndex2",)
    mixamo = [f"mixamorig:{n}" for n in ("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftArm", "LeftUpLeg")]
    res = R.resolve_auto(mixamo + ["mixamorig:Extra"], model.joint_names)
    assert res.map_name == "mixamo" and res.mapping()["chest"] == "mixamorig:Spine2"
    assert res.unmapped_source == ["mixamorig:Spine1", "mixamorig:Extra"]  # the test model has 2 spine joints
    cmu = ["Hips", "LHipJoint", "LeftUpLeg", "LowerBack", "Spine", "Spine1", "Neck", "Head"]
    assert R.resolve_auto(cmu, model.joint_names).map_name == "cmu"
    # a user map (JSON) round trip, with aliases
    jm = R.JointMap.from_dict({"name": "mine", "joints": {"pelvis": ["Bassin", "Hips"], "head": "Tete"}})
    jm.save(tmp_path / "m.json")
    again = R.get_map(str(tmp_path / "m.json"))
    assert again == jm and again.joints["pelvis"] == ("Bassin", "Hips")
    res = R.resolve(again, ["Hips", "Tete", "Other"], model.joint_names)
    assert res.mapping() == {"pelvis": "Hips", "head": "Tete"}
    user = R.resolve(R.JointMap.from_dict({"joints": {"no_such_joint": "Hips"}}), ["Hips"], model.joint_names)
    assert user.missing_targets == ["no_such_joint"]


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ([], "JSON object"),
        ({"joints": {}}, "non-empty"),
        ({"joints": {"pelvis": 3}}, "source joint name"),
        ({"joints": {"pelvis": "Hips", "head": "Hips"}}, "mapped to both"),
        ({"format": "other", "joints": {"pelvis": "Hips"}}, "format"),
        ({"version": 2, "joints": {"pelvis": "Hips"}}, "version"),
        ({"joints": {"pelvis": "Hips"}, "extra": 1}, "unknown key"),
    ],
)
def test_bad_maps(data, needle):
    with pytest.raises(JointMapError, match=needle):
        R.JointMap.from_dict(data)


def test_bad_map_files(tmp_path):
    with pytest.raises(JointMapError, match="unknown joint map"):
        R.get_map("nonsense")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(JointMapError, match="not valid JSON"):
        R.get_map(str(tmp_path / "bad.json"))
    with pytest.raises(JointMapError, match="no such"):
        R.get_map(str(tmp_path / "missing.json"))


def test_unknown_names_are_listed(model):
    with pytest.raises(BvhMappingError) as ei:
        R.resolve_auto(["Alpha", "Beta", "Gamma"], model.joint_names)
    assert ei.value.unknown == ["Alpha", "Beta", "Gamma"] and "Alpha, Beta, Gamma" in str(ei.value)
    jm = R.JointMap.from_dict({"joints": {"pelvis": "Hips"}})
    with pytest.raises(BvhMappingError, match="map 'user'"):
        R.resolve_auto(["Hips", "Beta"], model.joint_names, jm)


def test_sample_times_and_resample():
    t = R.sample_times(121, 120.0, 30.0)
    np.testing.assert_allclose(t, np.arange(31) * 4.0)
    np.testing.assert_allclose(R.sample_times(10, 30.0003, 30.0), np.arange(10))  # 0.033333 s == 30 fps
    np.testing.assert_allclose(R.sample_times(10, 60.0, 24.0, resample_rate=False), np.arange(10))
    np.testing.assert_allclose(R.sample_times(10, 24.0, 48.0, first=2, last=4), [2, 2.5, 3, 3.5, 4])
    with pytest.raises(ValueError, match="outside"):
        R.sample_times(10, 30, 30, first=5, last=12)
    rz = np.stack([euler_xyz_to_matrix([0, 0, a]) for a in (0.0, 1.0)])[:, None]
    pos = np.array([[[0.0, 0, 0]], [[2.0, 0, 0]]])
    r, p = R.resample(rz, pos, np.array([0.0, 0.25, 1.0]))
    np.testing.assert_allclose(r[1, 0], euler_xyz_to_matrix([0, 0, 0.25]), atol=1e-12)
    np.testing.assert_allclose(p[:, 0, 0], [0, 0.5, 2])


def test_quaternions_vectorised_match_the_reference():
    from atlas_addon.core.rotation import matrix_to_quat_xyzw

    rng = np.random.default_rng(5)
    m = euler_xyz_to_matrix(rng.uniform(-3.2, 3.2, (200, 3)))
    np.testing.assert_allclose(R.matrices_to_quats(m), matrix_to_quat_xyzw(m), atol=1e-12)
    np.testing.assert_allclose(R.quats_to_matrices(R.matrices_to_quats(m)), m, atol=1e-12)


def test_unwrap_euler_keeps_rotations_and_continuity():
    rng = np.random.default_rng(2)
    a = np.cumsum(rng.normal(0, 0.3, (60, 4, 3)), axis=0)  # wanders far beyond ±π
    principal = matrix_to_euler_xyz(euler_xyz_to_matrix(a))
    un = R.unwrap_euler_xyz(principal)
    np.testing.assert_allclose(euler_xyz_to_matrix(un), euler_xyz_to_matrix(a), atol=1e-9)
    assert np.abs(np.diff(un, axis=0)).max() < 1.5  # no 2π jumps left
    assert np.abs(np.diff(principal, axis=0)).max() > 3.0  # there were some


def test_axis_rotations_are_the_24_proper_ones():
    m = R.axis_rotations()
    assert m.shape == (24, 3, 3)
    np.testing.assert_allclose(np.linalg.det(m), 1.0)
    assert len({tuple(x.ravel()) for x in m}) == 24


def test_summary_is_json(model, tmp_path):
    make_source(model, tmp_path / "s.bvh", frames=2)
    plan, _ = _retarget(model, tmp_path / "s.bvh")
    s = json.loads(json.dumps(plan.summary()))
    assert s["map"] == "cmu" and s["motion_root"] == "pelvis" and s["unmapped_atlas_joints"] == ["root"]
