"""Driver plan (bpy-free): simple expressions whose coefficients reproduce the core's skeleton."""

import math

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import driverplan as dp
from atlas_addon.core import rigplan as rp
from atlas_addon.core.rotation import euler_xyz_to_matrix
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


@pytest.fixture(scope="module")
def plan(model):
    return dp.plan_drivers(model)


def _values(model, p: Params) -> dict[str, float]:
    p = p.resolved(model)
    vals = {}
    for kind, vec in (
        ("shape", p.shape),
        ("expression", p.expression),
        ("skeleton", p.skeleton),
        ("attributes", p.skeletal_attributes),
    ):
        for i, v in enumerate(vec):
            vals[dp.PARAM_PATHS[kind].format(i=i)] = float(v)
    return vals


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


def _channels(model, plan, p: Params, use_expressions=False):
    """(loc (J,3), scale (J,3)) the drivers would write."""
    out = dp.evaluate_plan(plan, _values(model, p), use_expressions=use_expressions)
    J = model.num_joints
    loc, scl = np.zeros((J, 3)), np.ones((J, 3))
    for d in plan.drivers:
        if d.kind == "location":
            loc[d.joint, d.index] = out[d.key]
        elif d.kind == "scale":
            scl[d.joint, d.index] = out[d.key]
    return loc, scl


def _blender_fk(model, loc, scl, pose, grot, gtrans):
    """Blender's pose evaluation: pose(j) = pose(p) · rest(p)⁻¹ · rest(j) · T(loc) · R(XYZ) · S, then the object."""
    rest = model.joint_rest_matrices
    J = model.num_joints
    out = np.zeros((J, 4, 4))
    for j in range(J):
        basis = np.eye(4)
        basis[:3, :3] = euler_xyz_to_matrix(pose[j]) @ np.diag(scl[j])
        basis[:3, 3] = loc[j]
        p = int(model.joint_parents[j])
        if p < 0:
            out[j] = rest[j] @ basis
        else:
            out[j] = out[p] @ np.linalg.inv(rest[p]) @ rest[j] @ basis
    obj = np.eye(4)
    obj[:3, :3] = euler_xyz_to_matrix(grot)
    obj[:3, 3] = gtrans
    return obj @ out


def test_every_expression_is_simple_and_fits(plan):
    assert plan.drivers
    for d in plan.drivers:
        assert dp.is_simple_subset(d.expression), d.expression
        assert len(d.expression) <= dp.MAX_EXPRESSION_LENGTH
        assert len({v.name for v in d.variables}) == len(d.variables)
        for v in d.variables:
            assert v.name not in dp.SIMPLE_FUNCTIONS and v.name.isidentifier()


def test_shape_key_drivers(model, plan):
    keys = plan.of_kind("shape") + plan.of_kind("expression")
    assert len(keys) == model.num_shape + model.num_expression
    mesh = rp.plan_mesh(model)
    for d in keys:
        assert d.owner == "KEY" and d.expression == "a" and len(d.variables) == 1
        i = int(d.variables[0].data_path.split("[")[1].split("]")[0])
        assert d.data_path == f'key_blocks["{mesh.key(d.kind, i).name}"].value'


def test_bone_drivers_only_touch_location_and_scale(model, plan):
    for d in plan.of_kind("location") + plan.of_kind("scale"):
        assert d.owner == "RIG"
        assert d.data_path.endswith(".location") or d.data_path.endswith(".scale")
        for v in d.variables:  # bones read the attribute values ℓ on the Key datablock
            assert v.source == "KEY_DATA" and v.data_path.startswith(f'["{dp.ATTRIBUTE_PROPERTY}"][')
        assert 1 <= len(d.variables) <= 3
    for d in plan.of_kind("attribute"):  # ℓ from latents + direct attributes only (never surface params)
        assert d.owner == "KEY_DATA" and d.data_path == f'["{dp.ATTRIBUTE_PROPERTY}"]'
        assert all(
            v.source == "RIG" and v.data_path.startswith(("atlas.skeleton[", "atlas.attributes[")) for v in d.variables
        )
    assert plan.array_properties == ((dp.ATTRIBUTE_PROPERTY, model.num_attributes),)
    assert not any("rotation" in d.data_path for d in plan.drivers)


@pytest.mark.parametrize("seed", range(3))
def test_attribute_drivers_are_the_skeletal_attributes(model, plan, seed):
    rng = np.random.default_rng(seed)
    p = _random_params(model, rng)
    out = dp.evaluate_plan(plan, _values(model, p), use_expressions=True)
    ell = model.skeletal_attributes(p)
    for d in plan.of_kind("attribute"):
        assert out[d.key] == pytest.approx(ell[d.index], abs=1e-8)


@pytest.mark.parametrize("seed", range(5))
def test_coefficients_reproduce_local_skeleton(model, plan, seed):
    rng = np.random.default_rng(seed)
    p = _random_params(model, rng)
    ell = model.skeletal_attributes(p)
    t_attr, log2s = model.local_skeleton(ell)
    want_loc = np.einsum("jba,jb->ja", model.prerotation_matrices, t_attr)  # PreRotᵀ · t_attr
    for use_expr, tol in ((False, 1e-8), (True, 1e-8)):
        loc, scl = _channels(model, plan, p, use_expressions=use_expr)
        np.testing.assert_allclose(loc, want_loc, atol=tol)
        np.testing.assert_allclose(scl, np.repeat(np.exp2(log2s)[:, None], 3, axis=1), rtol=tol, atol=tol)


@pytest.mark.parametrize("seed", range(5))
def test_blender_pose_formula_reproduces_forward(model, plan, seed):
    rng = np.random.default_rng(100 + seed)
    p = _random_params(model, rng).resolved(model)
    loc, scl = _channels(model, plan, p, use_expressions=True)
    mats = _blender_fk(model, loc, scl, p.pose, p.global_rotation, p.global_translation)
    out = model.forward(p, correctives=False)
    np.testing.assert_allclose(mats, out.joint_matrices, atol=1e-6)
    # and LBS with bind = rest reproduces the surface (Blender's Armature modifier)
    skin = mats @ model.inverse_bind
    x = model.rest_surface(p, correctives=False)[0].astype(np.float64)
    w = model.dense_skin_weights.astype(np.float64)
    verts = np.einsum("vj,jab,vb->va", w, skin[:, :3, :3], x) + w @ skin[:, :3, 3]
    np.testing.assert_allclose(verts, out.vertices, atol=1e-5)


def test_surface_parameters_do_not_move_bones(model, plan):
    p = Params(skeleton=[0.5, -0.3, 1.0])
    a = _channels(model, plan, p)
    q = p.copy()
    q.shape = np.full(model.num_shape, 3.0)
    q.expression = np.ones(model.num_expression)
    b = _channels(model, plan, q)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_many_latents_use_partial_sums():
    m = make_test_model(num_skeleton=60)
    plan = dp.plan_drivers(m)
    assert plan.partial_properties
    parts = plan.of_kind("partial")
    assert parts and all(d.owner == "KEY_DATA" and d.data_path.startswith('["atlas_partial_') for d in parts)
    for d in plan.drivers:
        assert dp.is_simple_subset(d.expression), (len(d.expression), d.expression)
    rng = np.random.default_rng(3)
    p = Params(skeleton=rng.normal(0, 1, 60), skeletal_attributes=rng.normal(0, 0.1, m.num_attributes))
    ell = m.skeletal_attributes(p)
    t_attr, log2s = m.local_skeleton(ell)
    want = np.einsum("jba,jb->ja", m.prerotation_matrices, t_attr)
    loc, scl = _channels(m, plan, p, use_expressions=True)
    np.testing.assert_allclose(loc, want, atol=1e-7)
    np.testing.assert_allclose(scl[:, 0], np.exp2(log2s), rtol=1e-7)


def test_nonzero_skeleton_mean_becomes_a_constant():
    m = make_test_model()
    arrays = dict(m.arrays)
    arrays["skeleton_mean"] = np.linspace(-0.1, 0.1, m.num_attributes).astype(np.float32)
    from atlas_addon.core.model import Model

    m2 = Model.from_arrays(arrays, dict(m.metadata))
    plan = dp.plan_drivers(m2)
    loc, scl = _channels(m2, plan, Params(), use_expressions=True)
    t_attr, log2s = m2.local_skeleton(m2.skeletal_attributes(Params()))
    np.testing.assert_allclose(loc, np.einsum("jba,jb->ja", m2.prerotation_matrices, t_attr), atol=1e-8)
    np.testing.assert_allclose(scl[:, 0], np.exp2(log2s), rtol=1e-8)
    assert any(d.constant != 0.0 for d in plan.of_kind("attribute"))


@pytest.mark.parametrize(
    "expr,ok",
    [
        ("a", True),
        ("-.5*a+1e-5*b", True),
        ("exp(.69*a)", True),
        ("a**2", False),
        ("a.real", False),
        ("__import__('os')", False),
        ("x" * 300, False),
        ("max(a, 0.2) * 3", True),
        ("'s'", False),
    ],
)
def test_simple_subset_checker(expr, ok):
    assert dp.is_simple_subset(expr) is ok


def test_format_linear_and_evaluate():
    e = dp.format_linear(0.25, [(1.0, "a"), (-1.0, "b"), (-0.000012345678, "c"), (3.0, "d")])
    assert e == ".25+a-b-1.2345678e-5*c+3*d"
    v = dp.evaluate_expression(e, {"a": 1, "b": 2, "c": 1e5, "d": 0.5})
    assert v == pytest.approx(0.25 + 1 - 2 - 1.2345678 + 1.5)
    assert dp.evaluate_expression(
        dp.format_linear(0.0, [(math.log(2), "a")], function="exp"), {"a": 1}
    ) == pytest.approx(2.0, rel=1e-8)
    assert dp.format_linear(0.0, []) == "0"
    names = dp.variable_names(60)
    assert len(set(names)) == 60 and names[:3] == ["a", "b", "c"] and names[26] == "a0"


# ---------------------------------------------------------------------- on every model (default body too)
def test_plan_on_every_model(any_model):
    m = any_model
    plan = dp.plan_drivers(m)
    assert all(dp.is_simple_subset(d.expression) for d in plan.drivers)
    assert len(plan.of_kind("shape")) == m.num_shape and len(plan.of_kind("expression")) == m.num_expression
    rng = np.random.default_rng(5)
    for _ in range(3):
        p = _random_params(m, rng).resolved(m)
        loc, scl = _channels(m, plan, p, use_expressions=True)
        mats = _blender_fk(m, loc, scl, p.pose, p.global_rotation, p.global_translation)
        np.testing.assert_allclose(mats, m.forward(p, correctives=False).joint_matrices, atol=1e-6)
