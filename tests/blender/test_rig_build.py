"""The built rig equals its plan: bones, rest frames, collections, mesh, vertex groups, shape keys."""

import bpy
import numpy as np

from atlas_addon import api, character
from atlas_addon.bridge import mesh_io
from atlas_addon.core import naming
from atlas_addon.core import rigplan as rp


def _build(model_path):
    rig = api.create_human(bpy.context, model=model_path)
    return rig, character.body_of(rig)


def test_armature(model_path, model):
    rig, _ = _build(model_path)
    plan = rp.plan_rig(model)
    arm = rig.data
    assert [b.name for b in arm.bones] and {b.name for b in arm.bones} == set(model.joint_names)
    assert len(arm.bones) == model.num_joints
    for spec in plan.bones:
        b = arm.bones[spec.name]
        assert (b.parent.name if b.parent else None) == spec.parent
        np.testing.assert_allclose(np.array(b.matrix_local), model.joint_rest_matrices[spec.index], atol=5e-6)
        assert abs(b.length - spec.length) < 1e-5
        assert not b.use_connect and b.inherit_scale == "FULL" and b.use_deform and b.use_local_location
        assert [c.name for c in b.collections] == [spec.collection]
        assert rig.pose.bones[spec.name].rotation_mode == "XYZ"
    assert {c.name for c in arm.collections_all} <= set(naming.BONE_COLLECTIONS)
    assert rig.rotation_mode == "XYZ"
    assert rig.atlas.role == "RIG" and rig.atlas.fingerprint == plan.fingerprint


def test_body_mesh(model_path, model):
    rig, body = _build(model_path)
    me = body.data
    assert body.parent == rig and body.atlas.role == "BODY" and rig.atlas.body == body
    assert np.allclose(np.array(body.matrix_parent_inverse), np.eye(4))
    assert len(me.vertices) == model.num_vertices
    sizes, corners, uvs = rp.mesh_topology(model)
    assert len(me.polygons) == sizes.size and len(me.loops) == corners.size
    got = np.empty(corners.size, dtype=np.int32)
    me.loops.foreach_get("vertex_index", got)
    np.testing.assert_array_equal(got, corners)
    if uvs is not None:
        uv = np.empty(corners.size * 2, dtype=np.float32)
        me.uv_layers.active.uv.foreach_get("vector", uv)
        np.testing.assert_allclose(uv.reshape(-1, 2), uvs, atol=1e-7)
    smooth = np.empty(len(me.polygons), dtype=bool)
    me.polygons.foreach_get("use_smooth", smooth)
    assert smooth.all()
    mods = [m for m in body.modifiers if m.type == "ARMATURE"]
    # the identity stage's surface first, then the live-corrective offsets (rest space), then the skin
    want = ["ATLAS Identity", *(["ATLAS Pose Correctives"] if model.has_correctives else []), "ATLAS_armature"]
    assert len(mods) == 1 and [m.name for m in body.modifiers] == want
    assert body.show_only_shape_key and body.active_shape_key_index == 0  # the stage blends the keys
    stage = rig.atlas.identity_stage
    assert stage.data == me and stage.parent == rig and stage.atlas.role == "STAGE"
    assert stage.hide_viewport and stage.hide_render and stage.hide_select and not stage.modifiers
    (mod,) = mods
    assert mod.type == "ARMATURE" and mod.object == rig
    assert mod.use_vertex_groups and not mod.use_bone_envelopes and not mod.use_deform_preserve_volume


def test_vertex_groups_are_the_skin_weights(model_path, model):
    _, body = _build(model_path)
    assert [g.name for g in body.vertex_groups] == model.joint_names
    from atlas_bpy_helpers import read_vertex_weights

    w = read_vertex_weights(body)
    np.testing.assert_allclose(w, model.dense_skin_weights, atol=1e-7)


def test_shape_keys(model_path, model):
    _, body = _build(model_path)
    plan = rp.plan_mesh(model)
    kbs = body.data.shape_keys.key_blocks
    assert [k.name for k in kbs] == [k.name for k in plan.shape_keys]
    assert body.data.shape_keys.use_relative
    for spec in plan.shape_keys:
        kb = kbs[spec.name]
        assert (kb.slider_min, kb.slider_max) == (spec.slider_min, spec.slider_max)
        co = mesh_io.read_shape_key_coordinates(body.data, spec.name)
        np.testing.assert_allclose(co, rp.shape_key_coordinates(model, spec), atol=1e-6)
    corr = kbs[naming.CORRECTIVE_KEY]
    assert corr.value == 1.0 and corr.lock_shape
    np.testing.assert_array_equal(
        mesh_io.read_shape_key_coordinates(body.data, naming.CORRECTIVE_KEY),
        mesh_io.read_shape_key_coordinates(body.data, naming.BASIS_KEY),
    )
    assert corr.mute == (not model.has_correctives)


def test_parameter_collections(model_path, model):
    rig, _ = _build(model_path)
    a = rig.atlas
    assert len(a.shape) == model.num_shape and len(a.expression) == model.num_expression
    assert len(a.skeleton) == model.num_skeleton and len(a.attributes) == model.num_attributes
    assert [it.name for it in a.attributes] == model.attribute_names
    assert [it.kind for it in a.attributes] == model.attribute_kinds
    assert [g.name for g in a.attribute_groups_ui] == list(dict.fromkeys(it.group for it in a.attributes))
    assert a.has_correctives == model.has_correctives


def test_corrective_key_follows_the_switch(model_path, model):
    rig, body = _build(model_path)
    kb = body.data.shape_keys.key_blocks[naming.CORRECTIVE_KEY]
    assert kb.value == 1.0 and kb.lock_shape and kb.mute == (not model.has_correctives)
    rig.atlas.correctives = False  # mutes the key (the shape-key sink of the live correctives)
    assert kb.mute
    rig.atlas.correctives = True
    assert kb.mute == (not model.has_correctives)


def test_bones_pointing_near_minus_y_keep_their_rest_frame(tmp_path):
    """Blender rebuilds bone matrices imprecisely near -Y (~1e-5 of roll); the builder compensates."""
    from atlas_bpy_helpers import random_params

    from atlas_addon.core.frames import aligned_frame
    from atlas_addon.core.model import Model
    from atlas_addon.core.rotation import matrix_to_quat_xyzw
    from atlas_addon.core.testing import make_test_model
    from atlas_addon.rig.builder import BuildReport

    m = make_test_model()
    arrays = dict(m.arrays)
    q = np.array(arrays["joint_prerotations"], dtype=np.float64)
    for name, ang in (("ankle_l", 5.5), ("ankle_r", 3.0), ("wrist_l", 6.0), ("head", 1.0)):
        j = m.joint_index(name)
        a = np.radians(ang)
        y = np.array([0.3 * np.sin(a), -np.cos(a), -np.sin(a)])
        frame = aligned_frame(y, np.array([0.0, 0.0, 1.0]))
        parent = m.rest.rotations[int(m.joint_parents[j])]
        q[j] = matrix_to_quat_xyzw(parent.T @ frame)
    arrays["joint_prerotations"] = q
    model = Model.from_arrays(arrays, dict(m.metadata))
    path = tmp_path / "forward_bones.npz"
    model.save(path)
    report = BuildReport()
    rig = api.create_human(bpy.context, model=str(path), report=report)
    assert report.rest_roll_error < 2e-6
    for j, n in enumerate(model.joint_names):
        np.testing.assert_allclose(np.array(rig.data.bones[n].matrix_local), model.joint_rest_matrices[j], atol=5e-6)
    rng = np.random.default_rng(7)
    for _ in range(5):
        api.set_params(rig, random_params(model, rng))
        out = model.forward(api.get_params(rig), correctives=True)
        assert np.abs(api.evaluated_joint_matrices(rig) - out.joint_matrices).max() <= 1e-5
        assert np.abs(api.evaluated_vertices(rig) - out.vertices).max() <= 1e-5
