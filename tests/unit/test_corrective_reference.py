"""The reference deformation the correctives are trained on beats LBS where it matters."""

import numpy as np
import pytest

from atlas_addon.core.rotation import euler_xyz_to_matrix
from atlas_addon.core.testing import make_test_model
from tools.correctives.mesh import adjacency, geodesic_distance, region_volume, smooth
from tools.correctives.metrics import RegionCache, evaluate_scenario, scenarios
from tools.correctives.reference import ReferenceDeformer, ReferenceSettings, dqs, matrices_to_quats, quat_mul


@pytest.fixture(scope="module")
def setup():
    model = make_test_model(correctives=False)
    deformer = ReferenceDeformer(model, ReferenceSettings())
    return model, deformer, RegionCache(model, deformer)


def _scenarios(model, deformer, kind, joints):
    return [s for s in scenarios(model, deformer) if s.kind == kind and model.joint_names[s.joint] in joints]


def test_quaternions_match_matrices():
    rng = np.random.default_rng(0)
    r = euler_xyz_to_matrix(rng.uniform(-3, 3, (200, 3)))
    q = matrices_to_quats(r)
    v = rng.normal(size=(200, 3))
    # rotate v by q (q v q*) and compare with R v
    vq = np.concatenate([v, np.zeros((200, 1))], axis=1)
    conj = q * [-1, -1, -1, 1]
    out = quat_mul(quat_mul(q, vq), conj)[:, :3]
    assert np.allclose(out, np.einsum("nij,nj->ni", r, v), atol=1e-12)


def test_dqs_is_exact_for_rigid_single_influence():
    rng = np.random.default_rng(1)
    rest = rng.normal(size=(50, 3))
    rot = euler_xyz_to_matrix(np.array([[0.3, -1.2, 2.0]]))[0]
    skin = np.concatenate([rot, [[0.1], [0.2], [-0.3]]], axis=1)[None]
    out = dqs(rest, skin, np.zeros((50, 1), dtype=np.int64), np.ones((50, 1)))
    assert np.allclose(out, rest @ rot.T + [0.1, 0.2, -0.3], atol=1e-12)


def test_rest_pose_reproduces_rest_surface(setup):
    model, deformer, _ = setup
    pose = np.zeros((model.num_joints, 3))
    # float32 skin weights sum to 1 only to ~1e-7, so LBS itself is exact to ~1e-7 m at rest
    assert np.abs(deformer.reference(pose) - deformer.rest).max() < 1e-6
    delta, _lbs, _ref = deformer.targets(pose)
    assert np.abs(delta).max() < 1e-6


def test_targets_reproduce_reference_through_lbs(setup):
    model, deformer, _ = setup
    pose = np.zeros((model.num_joints, 3))
    pose[model.joint_index("elbow_l")] = [1.5, 0.3, -0.2]
    pose[model.joint_index("knee_r")] = [1.2, 0.0, 0.0]
    delta, lbs, ref = deformer.targets(pose)
    assert np.abs(deformer.lbs(pose, rest=deformer.rest + delta) - ref).max() < 1e-4  # damped inverse
    # the engine's own LBS agrees with the deformer's
    out = model.forward(deformer.params(pose), correctives=False)
    assert np.abs(out.vertices - lbs).max() < 1e-5


def test_reference_keeps_elbow_and_knee_volume(setup):
    model, deformer, cache = setup
    found = _scenarios(model, deformer, "volume", ("elbow_l", "knee_l"))
    assert len(found) == 2  # the test model's limits (±86°) clip 90° and 120° to the same pose
    for sc in found:
        name = sc.name
        v = evaluate_scenario(cache, sc, {"lbs": deformer.lbs(sc.pose), "ref": deformer.reference(sc.pose)})
        assert v["lbs"]["volume_change_pct"] < -10.0, (name, v)  # LBS collapses
        assert abs(v["ref"]["volume_change_pct"]) < 1.0, (name, v)


def test_reference_has_no_candy_wrapper(setup):
    model, deformer, cache = setup
    (sc,) = _scenarios(model, deformer, "twist", ("wrist_l",))
    v = evaluate_scenario(cache, sc, {"lbs": deformer.lbs(sc.pose), "ref": deformer.reference(sc.pose)})
    assert v["lbs"]["radius_ratio_min"] < 0.75
    assert v["ref"]["radius_ratio_min"] > 0.85 and abs(v["ref"]["radius_ratio_mean"] - 1.0) < 0.1


def test_reference_is_local(setup):
    model, deformer, _ = setup
    pose = np.zeros((model.num_joints, 3))
    pose[model.joint_index("elbow_l")] = [1.5, 0.0, 0.0]
    diff = np.linalg.norm(deformer.reference(pose) - deformer.lbs(pose), axis=1)
    assert diff[deformer.rest[:, 0] < 0].max() < 1e-6  # the right side is untouched (float32-weight noise)
    assert diff.max() > 0.005


def test_mesh_helpers():
    # a closed unit cube made of triangles: volume 1; geodesics along the edges
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
    f = np.array(
        [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ]
    )
    assert region_volume(v, f) == pytest.approx(1.0)
    # open box (no top): closing the boundary loop with a fan gives the same volume
    assert region_volume(v, f[[0, 1, 4, 5, 6, 7, 8, 9, 10, 11]]) == pytest.approx(1.0)
    adj = adjacency(f, 8)
    d = geodesic_distance(v, adj, np.array([0]))
    assert d[0] == 0 and d[1] == pytest.approx(1.0) and d[6] == pytest.approx(1 + np.sqrt(2))
    s = smooth(v, adj, 50)
    assert np.allclose(s, s.mean(axis=0), atol=1e-3)  # uniform smoothing contracts to the centroid
