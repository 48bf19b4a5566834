"""The identity plan (bpy-free): static pose-bone channels that reproduce Model.forward in Blender's
pose formula, the Key's parameter mirror, and what the numbers behind the design say."""

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import identity as ident
from atlas_addon.core.model import Model
from atlas_addon.core.rotation import euler_xyz_to_matrix
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


def _random_params(model, rng) -> Params:
    return Params(
        shape=rng.normal(0, 1.5, model.num_shape),
        expression=rng.uniform(0, 1, model.num_expression),
        skeleton=rng.normal(0, 1.5, model.num_skeleton),
        skeletal_attributes=rng.normal(0, 0.15, model.num_attributes),
        pose=rng.normal(0, 0.4, (model.num_joints, 3)),
        global_rotation=rng.normal(0, 0.5, 3),
        global_translation=rng.normal(0, 1, 3),
    )


def _channels(model, p: Params):
    plan = ident.plan_bone_channels(model)
    loc, scale = plan.channels(p.skeleton, p.skeletal_attributes)
    return loc, np.repeat(scale[:, None], 3, axis=1)


def _blender_fk(model, loc, scl, pose, grot, gtrans):
    """Blender's pose evaluation: pose(j) = pose(p) · rest(p)⁻¹ · rest(j) · T(loc) · R(XYZ) · S, then the object."""
    rest = model.joint_rest_matrices
    out = np.zeros((model.num_joints, 4, 4))
    for j in range(model.num_joints):
        basis = np.eye(4)
        basis[:3, :3] = euler_xyz_to_matrix(pose[j]) @ np.diag(scl[j])
        basis[:3, 3] = loc[j]
        p = int(model.joint_parents[j])
        out[j] = rest[j] @ basis if p < 0 else out[p] @ np.linalg.inv(rest[p]) @ rest[j] @ basis
    obj = np.eye(4)
    obj[:3, :3] = euler_xyz_to_matrix(grot)
    obj[:3, 3] = gtrans
    return obj @ out


@pytest.mark.parametrize("seed", range(5))
def test_channels_reproduce_the_local_skeleton(model, seed):
    p = _random_params(model, np.random.default_rng(seed)).resolved(model)
    ell = model.skeletal_attributes(p)
    np.testing.assert_allclose(ident.plan_bone_channels(model).attributes(p.skeleton, p.skeletal_attributes), ell)
    t_attr, log2s = model.local_skeleton(ell)
    loc, scl = _channels(model, p)
    np.testing.assert_allclose(loc, np.einsum("jba,jb->ja", model.prerotation_matrices, t_attr), atol=1e-12)
    np.testing.assert_allclose(scl[:, 0], np.exp2(log2s), rtol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_blender_pose_formula_reproduces_forward(model, seed):
    """The template rest + the static channels + Blender's formula = Model.forward (joints and skin)."""
    p = _random_params(model, np.random.default_rng(100 + seed)).resolved(model)
    loc, scl = _channels(model, p)
    mats = _blender_fk(model, loc, scl, p.pose, p.global_rotation, p.global_translation)
    out = model.forward(p, correctives=False)
    np.testing.assert_allclose(mats, out.joint_matrices, atol=1e-9)
    skin = mats @ model.inverse_bind  # the Armature modifier with bind = rest
    x = model.rest_surface(p, correctives=False)[0].astype(np.float64)
    w = model.dense_skin_weights.astype(np.float64)
    verts = np.einsum("vj,jab,vb->va", w, skin[:, :3, :3], x) + w @ skin[:, :3, 3]
    np.testing.assert_allclose(verts, out.vertices, atol=1e-5)


def test_masks_plan_only_channels_attributes_reach(model):
    plan = ident.plan_bone_channels(model)
    assert plan.location_mask.shape == (model.num_joints, 3) and plan.scale_mask.shape == (model.num_joints,)
    assert plan.location_mask.any() and plan.scale_mask.any()
    reach_loc = (
        np.abs(
            np.einsum(
                "jba,jbn->jan", model.prerotation_matrices, model.attribute_translation.reshape(model.num_joints, 3, -1)
            )
        ).max(axis=2)
        > 1e-12
    )
    np.testing.assert_array_equal(plan.location_mask, reach_loc)
    np.testing.assert_array_equal(plan.scale_mask, np.abs(model.attribute_scale).max(axis=1) > 1e-12)
    loc, scale = plan.channels(np.ones(model.num_skeleton), np.full(model.num_attributes, 0.3))
    assert np.all(loc[~plan.location_mask] == 0.0) and np.all(scale[~plan.scale_mask] == 1.0)


def test_surface_parameters_never_reach_the_bones(model):
    p = Params(skeleton=[0.5, -0.3, 1.0]).resolved(model)
    q = p.copy()
    q.shape = np.full(model.num_shape, 3.0)
    q.expression = np.ones(model.num_expression)
    a, b = _channels(model, p), _channels(model, q)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_many_latents_and_a_nonzero_mean():
    """No expression length limit any more (the channels are computed, not driven): 60 latents and a
    non-zero mean skeleton are exact."""
    m = make_test_model(num_skeleton=60)
    arrays = dict(m.arrays)
    arrays["skeleton_mean"] = np.linspace(-0.1, 0.1, m.num_attributes).astype(np.float32)
    m2 = Model.from_arrays(arrays, dict(m.metadata))
    rng = np.random.default_rng(3)
    for mm in (m, m2):
        p = Params(skeleton=rng.normal(0, 1, 60), skeletal_attributes=rng.normal(0, 0.1, mm.num_attributes))
        p = p.resolved(mm)
        loc, scl = _channels(mm, p)
        t_attr, log2s = mm.local_skeleton(mm.skeletal_attributes(p))
        np.testing.assert_allclose(loc, np.einsum("jba,jb->ja", mm.prerotation_matrices, t_attr), atol=1e-12)
        np.testing.assert_allclose(scl[:, 0], np.exp2(log2s), rtol=1e-12)
    loc0, _ = _channels(m2, Params().resolved(m2))
    assert np.abs(loc0).max() > 0  # the mean skeleton alone moves the bones: channels are applied at build


def test_mirror_names_and_paths():
    assert ident.MIRROR_PROPERTIES == {"shape": "atlas_shape", "expression": "atlas_expression"}
    assert ident.mirror_path("shape", 3) == '["atlas_shape"][3]'
    assert ident.mirror_path("expression", 0) == '["atlas_expression"][0]'
    assert ident.RIG_VERSION >= 2
    with pytest.raises(ValueError):
        ident.mirror_path("skeleton-ish", 0)


def test_bone_channels_are_cached_per_model(model):
    assert ident.bone_channels(model) is ident.bone_channels(model)


def test_a_shaped_rest_skeleton_cannot_reproduce_forward(model):
    """Why the rest stays the template skeleton: re-binding the mesh to the shaped rest (as an export
    copy does) is not linear blend skinning of the template surface with the template bind, so posed
    blend regions differ (the default body: millimetres; docs/rig.md)."""
    from atlas_addon.core.skinning import linear_blend_skinning

    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(5):
        p = _random_params(model, rng).resolved(model)
        p.global_rotation[:] = 0
        p.global_translation[:] = 0
        out = model.forward(p, correctives=False)
        q0 = p.copy()
        q0.pose[:] = 0
        g0 = model.rest_joint_matrices_for(q0)
        bind = model.forward(q0, correctives=False).vertices  # the mesh bound to the shaped rest
        v = linear_blend_skinning(bind, (out.joint_matrices @ np.linalg.inv(g0))[:, :3, :], model._skin_slots)
        worst = max(worst, float(np.abs(v - out.vertices).max()))
    assert worst > 1e-4  # far above the 1e-5 m parity the live rig keeps
