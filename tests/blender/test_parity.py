"""The Blender rig reproduces Model.forward, pose correctives included (evaluated live by the handlers)."""

import numpy as np
from atlas_bpy_helpers import random_params

from atlas_addon import api, character
from atlas_addon.core import Params

N_SETS = 20
TOL = 1e-5  # m (vertices) and matrix entries


def test_rest_matches(model_path, model):
    import bpy

    rig = api.create_human(bpy.context, model=model_path)
    out = model.forward(Params(), correctives=True)
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=TOL)
    np.testing.assert_allclose(api.evaluated_joint_matrices(rig), out.joint_matrices, atol=TOL)


def test_random_parameter_sets(model_path, model, rng):
    import bpy

    rig = api.create_human(bpy.context, model=model_path)
    worst_v = worst_m = 0.0
    for i in range(N_SETS):
        p = random_params(model, rng)
        if i % 4 == 0:  # some sets with only skeleton parameters, some with a straight pose
            p.shape[:] = 0
            p.expression[:] = 0
        if i % 5 == 1:
            p.pose[:] = 0
        api.set_params(rig, p)
        stored = api.get_params(rig)  # float32 as Blender stores it
        assert stored.allclose(p, atol=1e-6)
        out = model.forward(stored, correctives=True)
        dv = np.abs(api.evaluated_vertices(rig) - out.vertices).max()
        dm = np.abs(api.evaluated_joint_matrices(rig) - out.joint_matrices).max()
        worst_v, worst_m = max(worst_v, dv), max(worst_m, dm)
        assert dv <= TOL, f"set {i}: vertex error {dv:.3g} m"
        assert dm <= TOL, f"set {i}: bone matrix error {dm:.3g}"
    print(f"parity over {N_SETS} sets: vertices {worst_v:.2e} m, bone matrices {worst_m:.2e}")


def test_extreme_but_valid_values(model_path, model):
    import bpy

    rig = api.create_human(bpy.context, model=model_path)
    p = Params(
        shape=np.full(model.num_shape, 5.0),
        expression=np.full(model.num_expression, 1.5),
        skeleton=np.full(model.num_skeleton, -3.0),
        skeletal_attributes=np.full(model.num_attributes, 0.3),
    )
    api.set_params(rig, p)
    out = model.forward(api.get_params(rig), correctives=True)
    assert np.abs(api.evaluated_vertices(rig) - out.vertices).max() <= TOL
    assert np.abs(api.evaluated_joint_matrices(rig) - out.joint_matrices).max() <= TOL


def test_small_driver_values_are_exact(model_path, model):
    """Blender 5.0's default driver curve would zero values in (0, 1e-4]: tiny parameters must work,
    through the shape-key drivers (reading the Key's mirror) and the static bone channels."""
    import bpy

    from atlas_addon.core import driverplan as dp
    from atlas_addon.core import identity as ident
    from atlas_addon.core import rigplan as rp

    rig = api.create_human(bpy.context, model=model_path)
    p = Params(
        skeleton=np.full(model.num_skeleton, 1e-3),
        skeletal_attributes=np.full(model.num_attributes, 2e-4),
        shape=np.full(model.num_shape, 3e-5),
    )
    api.set_params(rig, p)
    q = api.get_params(rig)
    plan = dp.plan_drivers(model, rp.plan_mesh(model))
    values = {ident.mirror_path("shape", i): float(v) for i, v in enumerate(q.shape)}
    want = dp.evaluate_plan(plan, values)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = rig.evaluated_get(dg)
    body = api.body_of(rig).evaluated_get(dg)
    checked = 0
    for d in plan.of_kind("shape"):
        got = body.data.shape_keys.key_blocks[d.data_path.split('"')[1]].value
        assert abs(got - want[d.key]) <= 1e-12 + 1e-6 * abs(want[d.key]), (d.data_path, got, want[d.key])
        checked += 1
    assert checked > 0
    loc, scale = ident.plan_bone_channels(model).channels(q.skeleton, q.skeletal_attributes)
    order = character.bone_order(rig, model)
    got_loc = np.array([pb.location for pb in ev.pose.bones])
    got_scale = np.array([pb.scale for pb in ev.pose.bones])
    np.testing.assert_allclose(got_loc, loc[order], atol=1e-7)
    np.testing.assert_allclose(got_scale, np.repeat(scale[order, None], 3, axis=1), rtol=1e-6)
    out = model.forward(q, correctives=True)
    assert np.abs(api.evaluated_joint_matrices(rig) - out.joint_matrices).max() <= TOL
