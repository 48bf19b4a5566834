import numpy as np

from atlas_addon.core import Params
from atlas_addon.core.posing import _inv_sim, local_rotations, relative_rest
from atlas_addon.core.rotation import euler_xyz_to_matrix
from atlas_addon.core.testing import make_test_model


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
