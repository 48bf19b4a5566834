"""Poses (bpy-free): local rotations recovered from posed matrices, arm chains and pose presets."""

import numpy as np
import pytest

from atlas_addon.core import Params, posing
from atlas_addon.core.posing import _inv_sim, local_rotations, relative_rest
from atlas_addon.core.rotation import euler_xyz_to_matrix
from atlas_addon.core.testing import make_test_model, mirror_params


def test_local_rotations_recover_the_pose_with_scaled_and_lengthened_bones():
    m = make_test_model(ring=8, rings_per_tube=3)
    rng = np.random.default_rng(0)
    p = Params(
        pose=rng.normal(0, 0.7, (m.num_joints, 3)),
        skeleton=rng.normal(size=m.num_skeleton),
        skeletal_attributes=rng.normal(0, 0.3, m.num_attributes),
    )
    posed = m.forward(p, correctives=False).joint_matrices
    rot = local_rotations(posed, m.joint_rest_matrices, m.joint_parents)
    assert np.allclose(rot, euler_xyz_to_matrix(p.pose), atol=1e-9)
    inv = _inv_sim(relative_rest(m.joint_rest_matrices, m.joint_parents))
    assert np.allclose(local_rotations(posed, None, m.joint_parents, inv), rot)


def test_inverse_similarity():
    rng = np.random.default_rng(1)
    r = euler_xyz_to_matrix(rng.normal(size=(5, 3)))
    m = np.zeros((5, 4, 4))
    m[:, :3, :3] = r * rng.uniform(0.5, 2, 5)[:, None, None]
    m[:, :3, 3] = rng.normal(size=(5, 3))
    m[:, 3, 3] = 1
    assert np.allclose(_inv_sim(m) @ m, np.eye(4), atol=1e-12)


@pytest.fixture(scope="module")
def model():
    return make_test_model()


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
    chains = posing.arm_chains(model)
    assert [c.side for c in chains] == ["L", "R"]
    for kind, angle in (("T_POSE", 0.0), ("A_POSE", 45.0)):
        pose = posing.pose_preset(model, params, kind)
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
    assert np.all(posing.pose_preset(model, params, "REST") == 0.0)


def test_pose_presets_are_mirror_symmetric(model):
    for kind in posing.POSE_PRESETS[:3]:
        pose = posing.pose_preset(model, None, kind)
        mirrored = mirror_params(model, Params(pose=pose)).pose
        np.testing.assert_allclose(mirrored, pose, atol=1e-9)


def test_demo_pose_and_unknown_kind(model):
    pose = posing.pose_preset(model, None, "demo")
    assert np.abs(pose).max() > 0.1
    with pytest.raises(ValueError):
        posing.pose_preset(model, None, "SIT")
