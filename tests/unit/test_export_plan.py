"""core.export_plan and core.bakeplan without Blender: the plan alone reproduces Model.forward."""

import numpy as np
import pytest

from atlas_addon.core import Params, posing
from atlas_addon.core import export_plan as ep
from atlas_addon.core import rigplan as rp
from atlas_addon.core.bakeplan import KeyAssigner
from atlas_addon.core.rotation import quat_xyzw_to_matrix

ARKIT = {
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff",
    "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight",
    "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight",
    "eyeSquintLeft", "eyeSquintRight", "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen",
    "jawRight", "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthFunnel", "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight", "mouthUpperUpLeft",
    "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
}  # fmt: skip


def _identity(model, seed=1):
    p = model.presets[model.preset_names[0]].resolved(model)
    p.skeletal_attributes = np.random.default_rng(seed).normal(0, 0.15, model.num_attributes)
    return p


def _samples(model, ident, n=6, seed=0):
    rng = np.random.default_rng(seed)
    demo = posing.pose_preset(model, ident, "DEMO")
    out = []
    for f in range(1, n + 1):
        p = ident.copy()
        p.pose = demo * f / n + rng.normal(0, 0.05, demo.shape)
        p.expression = rng.uniform(0, 0.8, model.num_expression)
        p.global_translation = np.array([0.05 * f, -0.1, 0.02])
        p.global_rotation = np.array([0.0, 0.02 * f, 0.3])
        out.append(ep.FrameSample(f, p))
    return out


@pytest.fixture(scope="module")
def plans(any_model):
    m = any_model
    ident = _identity(m)
    samples = _samples(m, ident)
    return {
        "model": m,
        "identity": ident,
        "samples": samples,
        "static": ep.plan_export(m, ident, samples[-1:], ep.export_settings("FBX")),
        "anim": ep.plan_export(m, ident, samples, ep.export_settings("GLTF", animation=True)),
        "plain": ep.plan_export(m, ident, samples, ep.export_settings("USD", animation=True, exact=False)),
    }


def test_rest_skeleton_is_the_shaped_skeleton_with_unit_scale(plans):
    m, ident, plan = plans["model"], plans["identity"], plans["static"]
    sk = plan.skeleton
    shaped = m.rest_joint_matrices_for(ident)
    np.testing.assert_allclose(sk.matrices[:, :3, 3], shaped[:, :3, 3], atol=1e-12)  # joint positions
    r = sk.matrices[:, :3, :3]
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    # skeleton-aligned rest orientations kept: the model's joint frames
    np.testing.assert_allclose(r, m.joint_rest_matrices[:, :3, :3], atol=1e-12)
    np.testing.assert_allclose(sk.scales, np.cbrt(np.linalg.det(shaped[:, :3, :3])), atol=1e-12)
    assert np.all(sk.lengths > 0) and sk.names == tuple(m.joint_names)
    # lengths follow the identity: a bone whose main child is a joint reaches it along its +Y
    bones = rp.plan_bones(m)
    for j, b in enumerate(bones):
        if b.length_from in m.joint_names:
            c = m.joint_names.index(b.length_from)
            along = r[j].T @ (shaped[c, :3, 3] - shaped[j, :3, 3])
            assert sk.lengths[j] == pytest.approx(max(along[1], 1e-3), rel=1e-9)


def test_bind_mesh_is_the_identity_at_rest(plans):
    m, ident, plan = plans["model"], plans["identity"], plans["static"]
    rest = Params(shape=ident.shape, skeleton=ident.skeleton, skeletal_attributes=ident.skeletal_attributes)
    np.testing.assert_allclose(plan.bind_vertices, m.forward(rest, correctives=False).vertices, atol=1e-6)
    # at zero pose the plan's skinning gives the bind mesh back (bind = rest)
    zero = ep.plan_export(m, ident, [ep.FrameSample(0, rest)], ep.export_settings("FBX"))
    np.testing.assert_allclose(ep.plan_lbs(zero, 0), plan.bind_vertices, atol=2e-6)
    assert not zero.target_names("corrective")  # nothing to correct at rest


@pytest.mark.parametrize("kind", ["static", "anim"])
def test_plan_reproduces_model_forward(plans, kind):
    """A standard LBS of the plan's data (bind mesh, morph targets, rest and posed joints) equals
    Model.forward at every frame, pose correctives included."""
    m, plan = plans["model"], plans[kind]
    for i, p in enumerate(plan.frame_params):
        ref = m.forward(p).vertices
        assert np.abs(ep.plan_lbs(plan, i) - ref).max() < 1e-5
    assert plan.max_plan_error < 1e-5
    assert plan.correctives_on == m.has_correctives


def test_without_exact_skinning_the_file_is_plain_lbs(plans):
    """exact=False: the morph data hold only pose correctives; the difference to the model is the
    skinning difference of a reshaped skeleton (what docs/export.md states)."""
    plan, exact = plans["plain"], plans["anim"]
    assert plan.max_plan_error > 10 * exact.max_plan_error
    assert plan.max_plan_error < 0.02  # millimetres, not centimetres
    assert exact.max_compensation > 0


def test_animation_channels_are_rotations_and_root_translation(plans):
    plan = plans["anim"]
    sk = plan.skeleton
    np.testing.assert_allclose(np.linalg.norm(plan.rotations, axis=-1), 1.0, atol=1e-12)
    assert not plan.locations[:, sk.parents >= 0].any()  # only roots translate
    assert np.abs(plan.locations[:, sk.roots]).max() > 0.01
    # shortest-path quaternions from frame to frame (no sign flips for engines that lerp)
    dots = np.einsum("fjc,fjc->fj", plan.rotations[1:], plan.rotations[:-1])
    assert dots.min() >= 0.0
    # the posed export skeleton puts every joint where the model does (unit scale everywhere)
    m = plans["model"]
    for i, p in enumerate(plan.frame_params):
        posed = ep.posed_from_basis(sk, plan.rotations[i], plan.locations[i])
        np.testing.assert_allclose(posed[:, :3, 3], m.skeleton(p).translations, atol=1e-9)
        assert np.allclose(quat_xyzw_to_matrix(plan.rotations[i]).shape, (m.num_joints, 3, 3))


def test_morph_targets_named_sparse_and_in_bind_space(plans):
    m, plan = plans["model"], plans["anim"]
    names = plan.target_names("expression")
    assert names == list(m.expression_names)
    if m.num_expression == 52:
        assert set(names) == ARKIT
    sigma = np.zeros(m.num_vertices)
    for k in range(m.skin_indices.shape[1]):
        sigma += m.skin_weights[:, k] * plan.skeleton.scales[m.skin_indices[:, k]]
    for t in plan.targets:
        assert t.indices.dtype == np.int32 and np.all(np.diff(t.indices) > 0)
        assert t.deltas.shape == (t.indices.size, 3) and t.indices.size <= m.num_vertices
        if t.kind == "expression":
            assert t.indices.size < m.num_vertices
            verts, d = m.expression_delta(t.index)
            np.testing.assert_allclose(t.deltas, sigma[verts, None] * d, rtol=1e-5, atol=1e-9)
    # one corrective target per distinct frame, switched by the bake's 1/0 layout
    corr = plan.target_names("corrective")
    assert len(corr) == (len(plan.frames) if m.has_correctives else len(corr))
    assert all(n.startswith(ep.CORRECTIVE_TARGET_PREFIX) for n in corr)
    w = plan.weights[:, len(plan.targets) - len(corr) :]
    assert np.all(w.sum(axis=1) <= 1.0)
    static = plans["static"]
    assert static.target_names("corrective") == [ep.CORRECTIVE_TARGET]
    assert static.weights[0, -1] == 1.0


def test_optional_targets_and_folded_expressions(plans):
    m, ident, samples = plans["model"], plans["identity"], plans["samples"]
    s = ep.export_settings("USD", shape_targets=True, expressions=False)
    plan = ep.plan_export(m, ident, samples[-1:], s)
    assert len(plan.target_names("shape")) == m.num_shape and not plan.target_names("expression")
    assert plan.max_plan_error < 1e-5  # expressions folded into the (exact) corrective target
    # a shape target adds the shape component at rest: weight 1 on component 0 == shape[0] += 1
    bumped = ident.copy()
    bumped.shape[0] += 1.0
    rest = Params(shape=bumped.shape, skeleton=ident.skeleton, skeletal_attributes=ident.skeletal_attributes)
    t = plan.target(plan.target_names("shape")[0])
    x = plan.bind_vertices.astype(np.float64).copy()
    x[t.indices] += t.deltas
    np.testing.assert_allclose(x, m.forward(rest, correctives=False).vertices, atol=2e-6)


def test_correctives_off_and_threshold(plans):
    m, ident, samples = plans["model"], plans["identity"], plans["samples"]
    plan = ep.plan_export(m, ident, samples[-1:], ep.export_settings("FBX"), correctives_on=False)
    assert not plan.correctives_on
    ref = m.forward(plan.frame_params[0], correctives=False).vertices
    assert np.abs(ep.plan_lbs(plan, 0) - ref).max() < 1e-5
    coarse = ep.plan_export(m, ident, samples[-1:], ep.export_settings("FBX", threshold=1e-4))
    fine = plans["static"]
    assert coarse.info["target_entries"] <= fine.info["target_entries"]
    assert coarse.max_plan_error < 2e-4


def test_settings_and_presets_as_data():
    for name, pr in ep.PRESETS.items():
        assert pr.name == name and pr.formats
        for fmt in pr.formats:
            s = ep.export_settings(fmt, name)
            kw = s.exporter_kwargs(pr.extension[fmt])
            if fmt == "FBX":
                assert kw["add_leaf_bones"] is False and kw["apply_scale_options"] == "FBX_SCALE_ALL"
                assert kw["global_scale"] == 1.0 and kw["use_mesh_modifiers"] is False
                assert kw["bake_anim_simplify_factor"] == 0.0
            elif fmt == "GLTF":
                assert kw["export_all_influences"] and kw["export_try_sparse_sk"] and not kw["export_leaf_bone"]
                assert kw["export_yup"] and kw["export_format"] == "GLB"
            else:
                assert kw["meters_per_unit"] == 1.0 and kw["export_animation"] and kw["export_shapekeys"]
    assert ep.default_preset("glb") == "WEB" and ep.default_preset("FBX") == "UNITY"
    assert ep.export_settings("gltf").exporter_kwargs(".gltf")["export_format"] == "GLTF_SEPARATE"
    assert ep.export_settings("USD", usd_points=True).exporter_kwargs(".usdc")["export_armatures"] is False
    with pytest.raises(ep.ExportError, match="unknown export format"):
        ep.export_settings("obj")
    with pytest.raises(ep.ExportError, match="unknown export preset"):
        ep.export_settings("FBX", "godot")
    with pytest.raises(ep.ExportError, match="is for FBX"):
        ep.export_settings("USD", "UNREAL")
    with pytest.raises(ep.ExportError, match="unknown export option"):
        ep.export_settings("FBX", animate=True)
    with pytest.raises(ep.ExportError, match="correctives"):
        ep.export_settings("FBX", correctives="maybe")
    with pytest.raises(ep.ExportError, match="empty frame range"):
        ep.export_settings("FBX", animation=True, frame_start=5, frame_end=2)
    with pytest.raises(ep.ExportError, match="USD exports only"):
        ep.export_settings("FBX", usd_points=True)
    s = ep.export_settings("FBX", "UNREAL")
    assert ep.export_file_name("My Hero/1", s) == "My_Hero_1_unreal.fbx"
    assert ep.export_file_name("ATLAS", ep.export_settings("USD")) == "ATLAS.usdc"


def test_plan_input_errors(plans):
    m, ident, samples = plans["model"], plans["identity"], plans["samples"]
    with pytest.raises(ep.ExportError, match="no frames"):
        ep.plan_export(m, ident, [], ep.export_settings("FBX"))
    with pytest.raises(ep.ExportError, match="ascending"):
        ep.plan_export(m, ident, samples[::-1], ep.export_settings("FBX", animation=True))
    with pytest.raises(ep.ExportError, match="exactly one frame"):
        ep.plan_export(m, ident, samples, ep.export_settings("FBX"))
    bad = samples[0].params.copy()
    bad.pose[3, 0] = np.nan
    with pytest.raises(ep.ParamsError, match=r"frame 1: .*finite"):
        ep.validate_samples(m, [ep.FrameSample(1, bad)])
    assert ep.check_identity_constant(m, samples)
    moved = samples[1].params.copy()
    moved.skeleton[0] += 0.5
    assert not ep.check_identity_constant(m, [samples[0], ep.FrameSample(2, moved)])


def test_key_assigner_reuses_equal_frames_and_skips_rest():
    z = np.zeros((4, 3))
    a = np.ones((4, 3)) * 1e-3
    b = a * 2
    sched = KeyAssigner.from_offsets([1, 2, 3, 4, 5, 6], [z, a, a + 1e-9, b, None, b])
    assert sched.assignment == [-1, 0, 0, 1, -1, 2]
    assert sched.num_keys == 3
    assert sched.keyframes(0) == [(1, 0.0), (2, 1.0), (3, 1.0), (4, 0.0)]
    w = sched.weights()
    assert w.shape == (6, 3) and w[1, 0] == 1 and w[4].sum() == 0
    with pytest.raises(ValueError, match="ascending"):
        KeyAssigner.from_offsets([3, 2], [a, a])
