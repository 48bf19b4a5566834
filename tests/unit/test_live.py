import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core.live import LiveCorrectives
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model(ring=8, rings_per_tube=3)


def host_flat(model, params, perm):
    mats = model.forward(params, correctives=False).joint_matrices[perm]  # host order
    return mats.transpose(0, 2, 1).astype(np.float32).reshape(-1)  # Blender: column-major floats


def test_live_correctives_from_host_matrices_match_the_model(model):
    rng = np.random.default_rng(0)
    perm = rng.permutation(model.num_joints)  # host bone order differs from the model's
    live = LiveCorrectives(model, [model.joint_names[i] for i in perm])
    for _ in range(5):
        p = Params(
            pose=rng.normal(0, 0.6, (model.num_joints, 3)),
            skeleton=rng.normal(size=model.num_skeleton),
            skeletal_attributes=rng.normal(0, 0.2, model.num_attributes),
        )
        delta = live.update_from_host(host_flat(model, p, perm))
        ref = model.correctives.evaluate(p.resolved(model).pose)
        assert delta is not None
        assert np.abs(delta - ref).max() < 2e-5  # float32 matrices from the host
    same = host_flat(model, p, perm)
    assert live.update_from_host(same) is None and live.skipped == 1
    assert live.update_from_host(host_flat(model, Params(), perm)) is not None
    assert np.all(live.delta == 0.0)


def test_live_requires_every_model_joint(model):
    with pytest.raises(KeyError):
        LiveCorrectives(model, model.joint_names[:-1])


def test_live_from_local_basis_matrices_and_tolerance(model):
    from atlas_addon.core.rotation import euler_xyz_to_matrix

    rng = np.random.default_rng(1)
    perm = rng.permutation(model.num_joints)
    live = LiveCorrectives(model, [model.joint_names[i] for i in perm])
    pose = rng.normal(0, 0.6, (model.num_joints, 3))
    basis = np.tile(np.eye(4), (model.num_joints, 1, 1))
    basis[:, :3, :3] = euler_xyz_to_matrix(pose) * 1.3  # driven bone scale must not matter
    basis[:, :3, 3] = rng.normal(size=(model.num_joints, 3))
    flat = basis[perm].transpose(0, 2, 1).astype(np.float32).reshape(-1)
    delta = live.update_from_host(flat, basis=True)
    assert np.abs(delta - model.correctives.evaluate(pose)).max() < 2e-5
    # a change far below the tolerance is ignored; above it is applied
    nudged = euler_xyz_to_matrix(pose + 1e-8)
    assert live.update_rotations(nudged, tolerance=1e-5) is None
    assert live.update_rotations(euler_xyz_to_matrix(pose + 0.1), tolerance=1e-5) is not None
