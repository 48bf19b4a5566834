"""Drivers: all simple, exactly the plan, idempotent; surface parameters never move bones; skeleton
parameters never touch pose rotations; many latents go through partial sums."""

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

from atlas_addon import api, character
from atlas_addon.core import Params
from atlas_addon.core import driverplan as dp
from atlas_addon.core import rigplan as rp
from atlas_addon.core.testing import make_test_model
from atlas_addon.drivers import native as drivers_native


def _drivers(rig):
    body = character.body_of(rig)
    return list(drivers_native.iter_character_drivers(rig, body.data.shape_keys))


def test_every_driver_is_simple_valid_and_planned(model_path, model):
    rig = api.create_human(bpy.context, model=model_path)
    plan = dp.plan_drivers(model, rp.plan_mesh(model))
    fcs = _drivers(rig)
    assert len(fcs) == len(plan.drivers)
    seen = set()
    for fc in fcs:
        d = fc.driver
        assert d.type == "SCRIPTED" and d.is_valid and d.is_simple_expression, (fc.data_path, d.expression)
        assert len(fc.keyframe_points) == 0 and len(fc.modifiers) == 0
        spec = drivers_native.spec_for(plan, fc)
        assert spec is not None and d.expression == spec.expression
        assert [v.name for v in d.variables] == [v.name for v in spec.variables]
        for v, vs in zip(d.variables, spec.variables):
            assert v.targets[0].data_path == vs.data_path
            assert v.targets[0].id == (rig if vs.source == "RIG" else character.body_of(rig).data.shape_keys)
        seen.add((fc.data_path, fc.array_index))
    assert not any("rotation" in p for p, _ in seen)


def test_rebuild_is_idempotent(model_path, model):
    rig = api.create_human(bpy.context, model=model_path)
    before = [(fc.data_path, fc.array_index, fc.driver.expression, len(fc.driver.variables)) for fc in _drivers(rig)]
    assert api.rebuild_drivers(rig) == len(before)
    drivers_native.apply_plan(dp.plan_drivers(model, rp.plan_mesh(model)), rig, character.body_of(rig).data.shape_keys)
    after = [(fc.data_path, fc.array_index, fc.driver.expression, len(fc.driver.variables)) for fc in _drivers(rig)]
    assert sorted(before) == sorted(after)


def test_surface_parameters_leave_bones_alone(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path)
    p = random_params(model, rng)
    api.set_params(rig, p)
    m0 = api.evaluated_joint_matrices(rig)
    v0 = api.evaluated_vertices(rig)
    q = api.get_params(rig)
    q.shape = rng.normal(0, 2, model.num_shape)
    q.expression = rng.uniform(0, 1, model.num_expression)
    api.set_params(rig, q)
    np.testing.assert_array_equal(api.evaluated_joint_matrices(rig), m0)
    assert np.abs(api.evaluated_vertices(rig) - v0).max() > 1e-4  # the surface did change


def test_skeleton_parameters_keep_pose_rotations(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path)
    p = random_params(model, rng)
    api.set_params(rig, p)
    rot0 = np.array([tuple(pb.rotation_euler) for pb in rig.pose.bones])
    # through the UI path (property update callbacks), not set_params
    rig.atlas.skeleton[0].value = 2.0
    rig.atlas.attributes[min(3, model.num_attributes - 1)].value = 0.25
    m1 = api.evaluated_joint_matrices(rig)
    rot1 = np.array([tuple(pb.rotation_euler) for pb in rig.pose.bones])
    np.testing.assert_array_equal(rot0, rot1)
    out = model.forward(api.get_params(rig), correctives=True)
    np.testing.assert_allclose(m1, out.joint_matrices, atol=1e-5)


def test_property_edits_update_the_mesh(model_path, model):
    """Editing one slider (update callback tags the rig) re-evaluates the body's shape keys."""
    rig = api.create_human(bpy.context, model=model_path)
    v0 = api.evaluated_vertices(rig)
    rig.atlas.shape[0].value = 2.0
    v1 = api.evaluated_vertices(rig)
    want = model.forward(api.get_params(rig), correctives=True).vertices
    np.testing.assert_allclose(v1, want, atol=1e-5)
    assert np.abs(v1 - v0).max() > 1e-4
    kb = character.body_of(rig).data.shape_keys.key_blocks[rp.plan_mesh(model).key("shape", 0).name]
    assert kb.value == pytest.approx(2.0)


def test_many_latents(tmp_path):
    """Skeleton latents reach the bones as computed channels, not driver expressions: any number of
    latents is exact (version 1 split long expressions into partial sums)."""
    model = make_test_model(num_skeleton=60)
    path = tmp_path / "k60.npz"
    model.save(path)
    rig = api.create_human(bpy.context, model=str(path))
    key = api.body_of(rig).data.shape_keys
    assert not [p for p in key.keys() if p.startswith("atlas_partial_")]  # noqa: SIM118 - an ID
    assert all(fc.driver.is_simple_expression for fc in _drivers(rig))
    rng = np.random.default_rng(0)
    p = Params(
        skeleton=rng.normal(0, 1, 60),
        skeletal_attributes=rng.normal(0, 0.1, model.num_attributes),
        pose=rng.normal(0, 0.3, (model.num_joints, 3)),
    )
    api.set_params(rig, p)
    out = model.forward(api.get_params(rig), correctives=True)
    np.testing.assert_allclose(api.evaluated_joint_matrices(rig), out.joint_matrices, atol=1e-5)
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=1e-5)


def test_model_update_is_detected_and_repaired(tmp_path):
    from atlas_addon.core import load_model
    from atlas_addon.core.errors import AtlasModelError
    from atlas_addon.core.model import Model

    m = make_test_model()
    path = tmp_path / "m.npz"
    m.save(path)
    rig = api.create_human(bpy.context, model=str(path))
    # a new version of the file: other skeleton basis (drivers stale, bones still fine)
    arrays = dict(m.arrays)
    arrays["skeleton_basis"] = (np.asarray(arrays["skeleton_basis"]) * 1.5).astype(np.float32)
    import os
    import time

    time.sleep(0.01)
    Model.from_arrays(arrays, dict(m.metadata)).save(path)
    os.utime(path, None)
    model = load_model(str(path))
    assert character.fingerprint_mismatch(rig, model)
    assert bpy.ops.atlas.rebuild_drivers() == {"FINISHED"}
    assert not character.fingerprint_mismatch(rig, model)
    api.set_params(rig, Params(skeleton=[1.0, 0.5]))
    out = model.forward(api.get_params(rig), correctives=True)
    np.testing.assert_allclose(api.evaluated_joint_matrices(rig), out.joint_matrices, atol=1e-5)
    # bones that no longer match cannot be repaired by drivers
    arrays["joint_offsets"] = np.asarray(arrays["joint_offsets"]) * 1.1
    Model.from_arrays(arrays, dict(m.metadata)).save(path)
    os.utime(path, (time.time() + 5, time.time() + 5))
    with pytest.raises(AtlasModelError, match="rest skeleton"):
        api.rebuild_drivers(rig)
