"""Live pose correctives in Blender: parity with Model.forward, switches, rotation modes,
constraints, playback, renders, several characters, save/reload, undo resets, baking."""

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params
from mathutils import Matrix

from atlas_addon import api, character, registration
from atlas_addon.core import Params, naming
from atlas_addon.core.posing import local_rotations
from atlas_addon.core.rotation import ROTATION_MODES, channel_rotations, euler_xyz_to_matrix, matrix_to_euler_xyz
from atlas_addon.drivers.correctives import bake, evaluator

TOL = 1e-5


@pytest.fixture
def corr_model_path(model_path, model):
    if not model.has_correctives:
        pytest.skip(f"model {model.name} has no correctives block")
    return model_path


def _key_offsets(rig):
    """Offsets in the character's active corrective sink (helper attribute or shape key)."""
    return evaluator.applied_offsets(rig)


def _update():
    bpy.context.view_layer.update()


def test_parity_with_correctives_over_random_poses(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    worst = 0.0
    for i in range(20):
        p = random_params(model, rng, pose_scale=0.5)
        api.set_params(rig, p)
        _update()
        out = model.forward(api.get_params(rig), correctives=True)
        assert np.abs(out.correctives).max() > 1e-4  # the poses really exercise the correctives
        err = np.abs(api.evaluated_vertices(rig) - out.vertices).max()
        worst = max(worst, err)
        assert err <= TOL, f"pose {i}: {err:.3g} m"
    print(f"live-corrective parity over 20 poses: {worst:.2e} m")


def test_rest_pose_gives_exactly_zero_correctives(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    api.set_params(rig, random_params(model, rng))
    _update()
    assert np.abs(_key_offsets(rig)).max() > 0
    p = api.get_params(rig)
    p.pose[:] = 0
    api.set_params(rig, p)
    _update()
    assert np.all(_key_offsets(rig) == 0.0)


def test_switch_off_zeroes_the_key_and_on_restores(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    api.set_params(rig, random_params(model, rng))
    _update()
    api.set_correctives_enabled(rig, False)
    _update()
    assert not api.correctives_enabled(rig)
    assert np.all(_key_offsets(rig) == 0.0)
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=False).vertices, atol=TOL
    )
    api.set_correctives_enabled(rig, True)
    _update()
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )


def test_any_rotation_mode_and_constraints_count(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    p = random_params(model, rng)
    api.set_params(rig, p)
    _update()
    want = api.corrective_offsets(rig)
    # same rotations expressed as quaternions / axis-angle / ZXY Euler
    for k, pb in enumerate(rig.pose.bones):
        m = pb.matrix_basis.copy()
        pb.rotation_mode = ("QUATERNION", "AXIS_ANGLE", "ZXY")[k % 3]
        pb.matrix_basis = m
    _update()
    assert np.abs(_key_offsets(rig) - want).max() < 1e-5
    # a constraint changes the evaluated pose: correctives follow the evaluated pose
    elbow = next(pb for pb in rig.pose.bones if "elbow" in pb.name)
    c = elbow.constraints.new("LIMIT_ROTATION")
    c.use_limit_x = True
    c.min_x = c.max_x = 0.9
    c.owner_space = "LOCAL"
    _update()
    mats = api.evaluated_joint_matrices(rig, world=False)
    pose = matrix_to_euler_xyz(local_rotations(mats, model.joint_rest_matrices, model.joint_parents))
    ref = model.correctives.evaluate(pose)
    assert np.abs(_key_offsets(rig) - ref).max() < 2e-5
    j = model.joint_index(elbow.name)
    assert abs(pose[j, 0] - p.pose[j, 0]) > 1e-3  # the constraint really changed the evaluated pose


def test_playback_follows_the_animation(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    scene = bpy.context.scene
    p0, p1 = random_params(model, rng), random_params(model, rng)
    p1.shape, p1.skeleton = p0.shape, p0.skeleton
    order = character.bone_order(rig, model)
    for frame, p in ((1, p0), (11, p1)):
        api.set_params(rig, p)
        for pb in rig.pose.bones:
            pb.keyframe_insert("rotation_euler", frame=frame)
    for f in (1, 4, 11):
        scene.frame_set(f)
        out = model.forward(api.get_params(rig), correctives=True)
        np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=TOL)
    st = evaluator.stats(rig)
    assert st["predicted"] > 0  # frame_change_pre predicted from the f-curves
    del order


def test_interactive_pose_change_needs_no_second_pass(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    api.set_params(rig, random_params(model, rng))
    _update()
    before = dict(evaluator.stats(rig))
    pb = rig.pose.bones[5]
    pb.rotation_euler.x += 0.3
    _update()
    after = evaluator.stats(rig)
    assert after["predicted"] == before["predicted"] + 1
    assert after["verified_rewrites"] == before["verified_rewrites"]
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )
    # nothing changed: no work, no write
    _update()
    bpy.context.scene.frame_set(bpy.context.scene.frame_current)
    assert evaluator.stats(rig)["writes"] == after["writes"]


def test_incremental_recomputes_only_affected_groups(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    api.set_params(rig, random_params(model, rng))
    _update()
    j = next(i for i, n in enumerate(model.joint_names) if "elbow" in n)
    rig.pose.bones[model.joint_names[j]].rotation_euler.x += 0.2
    _update()
    net = model.correctives
    fpos = int(np.nonzero(net.feature_joints == j)[0][0])
    assert evaluator.stats(rig)["groups_recomputed"] == len(net.groups_of_input[fpos])


def test_several_characters_are_independent(corr_model_path, model, rng):
    a = api.create_human(bpy.context, model=corr_model_path, name="A")
    b = api.create_human(bpy.context, model=corr_model_path, name="B")
    api.set_params(a, random_params(model, rng))
    api.set_params(b, random_params(model, rng))
    _update()
    kb = _key_offsets(b).copy()
    a.pose.bones[3].rotation_euler.z += 0.4
    _update()
    np.testing.assert_array_equal(_key_offsets(b), kb)
    for rig in (a, b):
        np.testing.assert_allclose(
            api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
        )


def test_survives_save_reload_and_cache_resets(corr_model_path, model, rng, tmp_path):
    rig = api.create_human(bpy.context, model=corr_model_path, name="Saved")
    api.set_params(rig, random_params(model, rng))
    _update()
    path = str(tmp_path / "c.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    rig = bpy.data.objects["Saved"]
    assert evaluator.on_depsgraph_update_post in bpy.app.handlers.depsgraph_update_post
    rig.pose.bones[4].rotation_euler.y += 0.3
    _update()
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )
    registration.on_reset()  # what undo/redo/load do: the next update rebuilds and rewrites
    rig.pose.bones[4].rotation_euler.y -= 0.1
    _update()
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )


def test_handlers_never_raise(corr_model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=corr_model_path, name="Broken")
    body = character.body_of(rig)
    api.set_params(rig, random_params(model, rng))
    _update()
    body.data.vertices.add(3)  # vertex count no longer matches the model
    body.data.update()
    rig.pose.bones[2].rotation_euler.x += 0.2
    _update()  # must not raise
    evaluator.on_depsgraph_update_post(bpy.context.scene, bpy.context.evaluated_depsgraph_get())
    evaluator.on_frame_change_post(bpy.context.scene, None)


def test_background_render_of_an_animation_gets_the_correctives(corr_model_path, model, rng, tmp_path):
    """frame_change handlers read the render depsgraph's pose (the original is stale there)."""
    rig = api.create_human(bpy.context, model=corr_model_path)
    scene = bpy.context.scene
    p0 = Params()
    p1 = random_params(model, rng, pose_scale=0.6)
    p1.global_rotation[:] = 0
    p1.global_translation[:] = 0
    for frame, p in ((1, p0), (2, p1)):
        api.set_params(rig, p)
        for pb in rig.pose.bones:
            pb.keyframe_insert("rotation_euler", frame=frame)
    scene.frame_set(1)
    seen = []

    def probe(scn, depsgraph=None):  # runs after our handler: record the key the renderer uses
        seen.append((scn.frame_current, depsgraph.mode if depsgraph else None, np.abs(_key_offsets(rig)).max()))

    bpy.app.handlers.frame_change_post.append(probe)
    try:
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = 16
        scene.frame_start, scene.frame_end = 1, 2
        scene.render.filepath = str(tmp_path / "f_")
        cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
        scene.collection.objects.link(cam)
        scene.camera = cam
        bpy.ops.render.render(animation=True)
    finally:
        bpy.app.handlers.frame_change_post.remove(probe)
    render = [s for s in seen if s[1] == "RENDER"]
    assert any(f == 1 and m == 0.0 for f, _, m in render)
    assert any(f == 2 and m > 1e-4 for f, _, m in render)


def test_bake_then_clear(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    scene = bpy.context.scene
    poses = [Params(), random_params(model, rng), random_params(model, rng)]
    for frame, p in zip((1, 3, 5), poses):
        p.global_rotation[:] = 0
        p.global_translation[:] = 0
        api.set_params(rig, p)
        for pb in rig.pose.bones:
            pb.keyframe_insert("rotation_euler", frame=frame)
    live = {}
    for f in range(1, 6):
        scene.frame_set(f)
        live[f] = api.evaluated_vertices(rig)
    res = api.bake_correctives(rig, 1, 5)
    assert res.frames == 5 and 1 <= res.keys <= 4  # frame 1 is the rest pose: no key
    assert rig.atlas.correctives_baked
    for f in range(1, 6):
        scene.frame_set(f)
        assert np.all(_key_offsets(rig) == 0.0)  # the live key is paused
        np.testing.assert_allclose(api.evaluated_vertices(rig), live[f], atol=TOL)
    assert api.clear_baked_correctives(rig) == res.keys
    assert not bake.baked_keys(rig) and not rig.atlas.correctives_baked
    scene.frame_set(3)
    np.testing.assert_allclose(api.evaluated_vertices(rig), live[3], atol=TOL)


def test_bake_operator_and_cancel(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    bpy.context.view_layer.objects.active = rig
    rig.pose.bones[6].rotation_euler.x = 0.8
    rig.pose.bones[6].keyframe_insert("rotation_euler", frame=1)
    assert bpy.ops.atlas.bake_correctives(frame_start=1, frame_end=3) == {"FINISHED"}
    assert rig.atlas.correctives_baked and len(bake.baked_keys(rig)) == 1  # identical frames share a key
    assert bpy.ops.atlas.clear_baked_correctives() == {"FINISHED"}
    gen = bake.iter_bake(rig, 1, 10)
    next(gen)
    gen.close()  # Esc in the modal operator
    assert not bake.baked_keys(rig) and not rig.atlas.correctives_baked


def test_fast_nodes_sink_by_default_and_duplicates_repair(corr_model_path, model, rng):
    from atlas_addon.drivers.correctives import sink as corrective_sink

    rig = api.create_human(bpy.context, model=corr_model_path, name="Orig")
    assert evaluator.sink_kind(rig) == "NODES"
    body = character.body_of(rig)
    assert [m.name for m in body.modifiers][:2] == ["ATLAS Identity", corrective_sink.MODIFIER]  # before the Armature
    api.set_params(rig, random_params(model, rng))
    _update()
    key_kb = body.data.shape_keys.key_blocks[naming.CORRECTIVE_KEY]
    a = np.empty(len(body.data.vertices) * 3, np.float32)
    key_kb.points.foreach_get("co", a)
    b = np.empty_like(a)
    body.data.shape_keys.key_blocks[naming.BASIS_KEY].points.foreach_get("co", b)
    assert np.all(a == b)  # the shape-key sink is idle
    # Shift+D: the copy must not show the original's correctives; it falls back, then repairs
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (rig, body))
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.object.duplicate() == {"FINISHED"}
    copy = next(o for o in bpy.context.selected_objects if o.type == "ARMATURE")
    api.set_params(copy, random_params(model, rng))
    _update()
    assert evaluator.sink_kind(copy) == "SHAPE_KEY"
    want = model.forward(api.get_params(copy), correctives=True).vertices
    np.testing.assert_allclose(api.evaluated_vertices(copy), want, atol=TOL)
    assert api.repair_correctives(copy)
    copy.pose.bones[3].rotation_euler.x += 0.2
    _update()
    assert evaluator.sink_kind(copy) == "NODES" and copy.atlas.corrective_helper != rig.atlas.corrective_helper
    np.testing.assert_allclose(
        api.evaluated_vertices(copy), model.forward(api.get_params(copy), correctives=True).vertices, atol=TOL
    )
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )
    # helper deleted by the user: falls back to the shape key, still exact
    bpy.data.objects.remove(rig.atlas.corrective_helper)
    rig.pose.bones[3].rotation_euler.x += 0.2
    _update()
    assert evaluator.sink_kind(rig) == "SHAPE_KEY"
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )


def test_shape_key_target_gives_the_same_result(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path)
    rig.atlas.corrective_target = "SHAPE_KEY"
    for _ in range(5):
        api.set_params(rig, random_params(model, rng, pose_scale=0.5))
        _update()
        assert evaluator.sink_kind(rig) == "SHAPE_KEY"
        np.testing.assert_allclose(
            api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
        )
    helper = rig.atlas.corrective_helper
    assert np.all(corrective_sink_read(helper) == 0.0)  # the idle sink holds nothing
    rig.atlas.corrective_target = "NODES"
    rig.pose.bones[9].rotation_euler.z += 0.2
    _update()
    assert evaluator.sink_kind(rig) == "NODES"
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )


def corrective_sink_read(helper):
    from atlas_addon.drivers.correctives import sink as corrective_sink

    return corrective_sink.read_nodes(helper)


def test_undo_restores_pose_and_correctives(corr_model_path, model, rng):
    rig = api.create_human(bpy.context, model=corr_model_path, name="U")
    api.set_params(rig, random_params(model, rng))
    _update()
    bpy.ops.ed.undo_push(message="pose A")
    want = model.forward(api.get_params(rig), correctives=True).vertices
    rig.pose.bones[7].rotation_euler.x += 0.7
    _update()
    bpy.ops.ed.undo_push(message="pose B")
    assert bpy.ops.ed.undo() == {"FINISHED"}
    rig = bpy.data.objects["U"]
    _update()
    np.testing.assert_allclose(api.evaluated_vertices(rig), want, atol=TOL)
    assert bpy.ops.ed.redo() == {"FINISHED"}
    rig = bpy.data.objects["U"]
    _update()
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
    )


def test_bake_uses_the_characters_own_scene_and_logs_progress(corr_model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=corr_model_path, name="Elsewhere")
    home = bpy.context.scene
    p = random_params(model, rng)
    p.global_rotation[:] = 0
    p.global_translation[:] = 0
    for frame, q in ((1, Params()), (3, p)):
        api.set_params(rig, q)
        for pb in rig.pose.bones:
            pb.keyframe_insert("rotation_euler", frame=frame)
    home.frame_set(3)
    live = api.evaluated_vertices(rig)
    home.frame_set(2)
    other = bpy.data.scenes.new("Other")  # the context's scene does not show the character
    other.frame_set(7)
    caplog.set_level("INFO", logger="atlas")
    with bpy.context.temp_override(scene=other, view_layer=other.view_layers[0]):
        assert bpy.context.scene == other
        res = api.bake_correctives(rig, 1, 3, verbose=True)
    assert res.frames == 3 and res.keys >= 1
    assert other.frame_current == 7 and home.frame_current == 2  # both scenes keep their frame
    assert any("baking correctives of 'Elsewhere': 100%" in r.getMessage() for r in caplog.records)
    home.frame_set(3)
    np.testing.assert_allclose(api.evaluated_vertices(rig), live, atol=TOL)


def _blender_rotations(rig) -> np.ndarray:
    """Blender's own local rotation of every pose bone (matrix_basis without its driven scale)."""
    m = np.array([np.array(pb.matrix_basis)[:3, :3] for pb in rig.pose.bones])
    return m / np.linalg.norm(m, axis=1, keepdims=True)


def _channels(rig):
    from atlas_addon.bridge import armature_io

    return [pb.rotation_mode for pb in rig.pose.bones], *armature_io.read_rotation_channels(rig)


@pytest.mark.parametrize("mode", ROTATION_MODES)
def test_every_rotation_mode_gives_the_same_pose_and_correctives(corr_model_path, model, rng, mode):
    """Parameter reading and the live correctives use one conversion (core.rotation.channel_rotations):
    for every rotation mode they agree with Blender's own matrices and with Model.forward."""
    rig = api.create_human(bpy.context, model=corr_model_path)
    p = random_params(model, rng, pose_scale=0.5)
    api.set_params(rig, p)
    _update()
    want_rot = euler_xyz_to_matrix(api.get_params(rig).pose)
    want_offsets = api.corrective_offsets(rig).copy()
    for pb in rig.pose.bones:  # the same rotations expressed in ``mode``
        m = pb.matrix_basis.copy()
        pb.rotation_mode = mode
        pb.matrix_basis = m
    g = rig.matrix_basis.copy()
    rig.rotation_mode = mode
    rig.matrix_basis = g
    _update()
    np.testing.assert_allclose(channel_rotations(*_channels(rig)), _blender_rotations(rig), atol=2e-6)
    q = api.get_params(rig)
    order = character.bone_order(rig, model)
    np.testing.assert_allclose(euler_xyz_to_matrix(q.pose), want_rot, atol=2e-6)
    np.testing.assert_allclose(
        euler_xyz_to_matrix(q.global_rotation), euler_xyz_to_matrix(p.global_rotation), atol=2e-6
    )
    assert np.abs(_key_offsets(rig) - want_offsets).max() < 1e-5
    np.testing.assert_allclose(api.evaluated_vertices(rig), model.forward(q, correctives=True).vertices, atol=TOL)
    # animated in this mode: frame changes are predicted from the channels, and the prediction holds
    path = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")
    other = random_params(model, rng, pose_scale=0.5).pose
    for frame, pose in ((1, q.pose), (9, other)):
        rot = euler_xyz_to_matrix(pose)
        for k, pb in enumerate(rig.pose.bones):
            basis = np.array(pb.matrix_basis)
            basis[:3, :3] = rot[order[k]] * np.linalg.norm(basis[:3, :3], axis=0)  # keep the driven scale
            pb.matrix_basis = Matrix(basis.tolist())
            pb.keyframe_insert(path, frame=frame)
    scene = bpy.context.scene
    scene.frame_set(1)
    before = dict(evaluator.stats(rig))
    for f in (3, 6):
        scene.frame_set(f)
        np.testing.assert_allclose(
            api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=TOL
        )
    after = evaluator.stats(rig)
    assert after["predicted"] >= before["predicted"] + 2
    assert after["verified_rewrites"] == before["verified_rewrites"]  # the channel conversion was right


def test_degenerate_rotation_channels_convert_as_blender_does(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    cases = [
        ("QUATERNION", "rotation_quaternion", (0.0, 0.0, 0.0, 0.0)),  # Blender: 180° about X
        ("QUATERNION", "rotation_quaternion", (2.0, 0.5, -1.0, 0.25)),  # not normalised
        ("AXIS_ANGLE", "rotation_axis_angle", (1.0, 0.0, 0.0, 0.0)),  # zero axis: identity
        ("AXIS_ANGLE", "rotation_axis_angle", (0.7, 0.0, 3.0, 4.0)),  # axis not normalised
        ("ZYX", "rotation_euler", (0.3, -1.2, 2.5)),
    ]
    for pb, (mode, prop, value) in zip(rig.pose.bones, cases):
        pb.rotation_mode = mode
        setattr(pb, prop, value)
    _update()
    n = len(cases)
    modes, eul, quat, aa = _channels(rig)
    got = channel_rotations(modes[:n], eul[:n], quat[:n], aa[:n])
    np.testing.assert_allclose(got, _blender_rotations(rig)[:n], atol=2e-6)
    pose = api.get_params(rig).pose
    assert np.all(np.isfinite(pose))
