"""The identity stays out of the per-pose path (issue 13; docs/rig.md, "Evaluation path").

A pose change must not re-run the Key's drivers or re-blend the shape keys; every way the identity
can change (slider, ``set_params``, ``foreach_set`` without callbacks, keyframes, a driver on a
parameter, undo, Shift+D) must reach what Blender evaluates, exactly."""

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

from atlas_addon import api, character
from atlas_addon.bridge import mesh_io
from atlas_addon.core import identity as ident
from atlas_addon.drivers import stage

TOL = 1e-5


def _error(rig, model=None) -> float:
    bpy.context.view_layer.update()
    model = model or character.model_for(rig)
    out = model.forward(api.get_params(rig), correctives=True)
    v = np.abs(api.evaluated_vertices(rig) - out.vertices).max()
    j = np.abs(api.evaluated_joint_matrices(rig) - out.joint_matrices).max()
    return float(max(v, j))


class _Updates:
    """The datablocks each depsgraph evaluation re-evaluated (``depsgraph.updates`` in the post handlers)."""

    def __init__(self):
        self.seen: list[tuple[str, bool]] = []
        bpy.app.handlers.depsgraph_update_post.append(self)
        bpy.app.handlers.frame_change_post.append(self)

    def __call__(self, scene, depsgraph=None):
        if depsgraph is not None:
            self.seen += [(u.id.original.name, u.is_updated_geometry) for u in depsgraph.updates]

    def remove(self):
        for lst in (bpy.app.handlers.depsgraph_update_post, bpy.app.handlers.frame_change_post):
            while self in lst:
                lst.remove(self)


def test_pose_changes_and_played_frames_leave_the_identity_alone(model_path, model, rng):
    """What the design is for: the Key (its drivers, the shape-key blend on the stage) is not
    evaluated by a pose change or a played frame, only by an identity change."""
    rig = api.create_human(bpy.context, model=model_path)
    api.set_params(rig, random_params(model, rng))
    body = character.body_of(rig)
    key, st = body.data.shape_keys, rig.atlas.identity_stage
    bpy.context.view_layer.update()
    watch = _Updates()
    try:

        def identity_evaluated() -> bool:
            return any(name == key.name or (name == st.name and geom) for name, geom in watch.seen)

        for k in range(5):  # pose edits through RNA, as the UI does
            rig.pose.bones[2 + k].rotation_euler.x += 0.2
            assert _error(rig, model) <= TOL
        assert watch.seen and not identity_evaluated()
        for f in (1, 9):  # an animation of every bone
            api.set_params(rig, random_params(model, rng), transform=False)
            for pb in rig.pose.bones:
                pb.keyframe_insert("rotation_euler", frame=f)
        bpy.context.scene.frame_set(1)
        watch.seen.clear()
        for f in (2, 5, 8):
            bpy.context.scene.frame_set(f)
            assert _error(rig, model) <= TOL
        assert watch.seen and not identity_evaluated()
        rig.atlas.shape[0].value += 0.5  # an identity change does reach the Key and the stage
        bpy.context.view_layer.update()
        assert identity_evaluated()
    finally:
        watch.remove()


def test_every_way_of_changing_the_identity_reaches_the_body(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path)
    api.set_params(rig, random_params(model, rng))
    assert _error(rig, model) <= TOL
    a = rig.atlas
    # sliders (update callbacks)
    a.shape[1].value = -1.5
    a.expression[0].value = 0.7
    a.skeleton[0].value = 2.0
    a.attributes[3].value = -0.2
    assert _error(rig, model) <= TOL
    # foreach_set without callbacks (scripts, other add-ons): the post handler applies it
    vals = np.full(len(a.skeleton), 0.6, dtype=np.float32)
    a.skeleton.foreach_set("value", vals)
    a.shape.foreach_set("value", np.full(len(a.shape), -0.4, dtype=np.float32))
    rig.update_tag()
    assert _error(rig, model) <= TOL
    # a driver on a parameter (evaluated values are read after the evaluation)
    rig["dial"] = 0.3
    fc = rig.driver_add("atlas.skeleton[1].value")
    fc.driver.type = "AVERAGE"
    var = fc.driver.variables.new()
    var.targets[0].id = rig
    var.targets[0].data_path = '["dial"]'
    rig["dial"] = 1.1
    rig.update_tag()
    bpy.context.view_layer.update()
    bpy.context.view_layer.update()
    assert a.skeleton[1].value == pytest.approx(1.1)
    assert _error(rig, model) <= TOL


def test_keyframed_identity_plays_back_exactly(model_path, model, rng):
    """Facial animation and animated bodies: keyed expression, shape and skeleton sliders in the
    rig's action (what animation import writes) are applied from the f-curves at each frame."""
    rig = api.create_human(bpy.context, model=model_path)
    a = rig.atlas
    for f, (e, s, k) in ((1, (0.0, -1.0, 0.0)), (11, (1.0, 2.0, 1.5))):
        a.expression[0].value, a.shape[0].value, a.skeleton[0].value = e, s, k
        rig.pose.bones[4].rotation_euler.x = 0.05 * f
        for path in ("atlas.expression[0].value", "atlas.shape[0].value", "atlas.skeleton[0].value"):
            rig.keyframe_insert(path, frame=f)
        rig.pose.bones[4].keyframe_insert("rotation_euler", frame=f)
    scene = bpy.context.scene
    for f in (1, 3, 6, 11, 2):
        scene.frame_set(f)
        assert 0.0 <= a.expression[0].value <= 1.0
        assert _error(rig, model) <= TOL, f
    mirror = character.body_of(rig).data.shape_keys[ident.MIRROR_PROPERTIES["expression"]]
    assert mirror[0] == pytest.approx(a.expression[0].value, abs=1e-6)


def test_undo_restores_identity_and_body_together(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path)
    name = rig.name
    api.set_params(rig, random_params(model, rng))
    bpy.ops.ed.undo_push(message="start")
    rig.atlas.skeleton[0].value = 3.0
    rig.atlas.shape[0].value = -3.0
    bpy.ops.ed.undo_push(message="sliders")
    assert _error(rig, model) <= TOL
    assert bpy.ops.ed.undo() == {"FINISHED"}
    rig = bpy.data.objects[name]
    assert rig.atlas.skeleton[0].value != 3.0
    assert _error(rig, model) <= TOL
    assert bpy.ops.ed.redo() == {"FINISHED"}
    rig = bpy.data.objects[name]
    assert rig.atlas.skeleton[0].value == pytest.approx(3.0)
    assert _error(rig, model) <= TOL


def test_shift_d_copy_is_exact_before_and_after_it_gets_its_own_stage(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path, name="Orig")
    body = character.body_of(rig)
    api.set_params(rig, random_params(model, rng))
    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(o in (rig, body))
    vl.objects.active = rig
    before = set(bpy.data.objects)
    assert bpy.ops.object.duplicate() == {"FINISHED"}
    copy = next(o for o in bpy.data.objects if o not in before and o.type == "ARMATURE")
    cbody = next(c for c in copy.children if c.atlas.role == "BODY")
    assert stage.stage_problem(copy, cbody) == "foreign"  # it still points at the original's stage
    copy.atlas.shape[0].value = 3.0  # the copy's identity differs from the original's at once
    copy.pose.bones[3].rotation_euler.z += 0.5
    vl.update()
    vl.update()  # the handler saw the foreign stage: the copy blends its own keys (exact, slower)
    out = model.forward(character.get_params(copy, model), correctives=True)
    got = mesh_io.evaluated_vertices(cbody, bpy.context.evaluated_depsgraph_get())
    assert np.abs(got - out.vertices).max() <= TOL
    assert _error(rig, model) <= TOL  # the original is untouched
    api.get_params(copy)  # scripts: the first API call gives the copy its own stage (the UI: a timer)
    assert stage.stage_problem(copy, cbody) is None and copy.atlas.identity_stage != rig.atlas.identity_stage
    assert cbody.show_only_shape_key
    for _ in range(2):
        api.set_params(copy, random_params(model, rng))
        api.set_params(rig, random_params(model, rng))
        assert _error(copy, model) <= TOL and _error(rig, model) <= TOL


def test_a_deleted_stage_falls_back_and_is_restored(model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=model_path)
    api.set_params(rig, random_params(model, rng))
    bpy.data.objects.remove(rig.atlas.identity_stage)
    caplog.set_level("WARNING", logger="atlas")
    rig.atlas.shape[0].value = 1.0
    bpy.context.view_layer.update()
    body = character.body_of(rig)
    assert not body.show_only_shape_key  # the handler let the body blend its own keys meanwhile
    out = model.forward(character.get_params(rig, model), correctives=True)  # (not the API: it would repair)
    got = mesh_io.evaluated_vertices(body, bpy.context.evaluated_depsgraph_get())
    assert np.abs(got - out.vertices).max() <= TOL
    assert stage.stage_problem(rig, body) == "it has no identity stage"
    api.repair_character(rig)  # (any API call gives it a stage again; the UI: a timer)
    assert stage.stage_problem(rig) is None and body.show_only_shape_key and _error(rig, model) <= TOL


def test_skeleton_channels_are_static_locked_and_follow_the_parameters(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path)
    p = random_params(model, rng)
    api.set_params(rig, p)
    assert not (rig.animation_data and rig.animation_data.drivers)  # nothing on the armature is driven
    plan = ident.bone_channels(model)
    order = character.bone_order(rig, model)
    q = api.get_params(rig)
    loc, scale = plan.channels(q.skeleton, q.skeletal_attributes)
    got_loc = np.array([tuple(pb.location) for pb in rig.pose.bones])
    got_scale = np.array([tuple(pb.scale) for pb in rig.pose.bones])
    m = plan.location_mask[order]
    np.testing.assert_allclose(got_loc[m], loc[order][m], atol=1e-7)
    np.testing.assert_allclose(got_scale[plan.scale_mask[order]][:, 0], scale[order][plan.scale_mask[order]], rtol=1e-6)
    locks = np.array([tuple(pb.lock_location) for pb in rig.pose.bones])
    assert np.all(locks[m]) and all(all(rig.pose.bones[k].lock_scale) for k in np.nonzero(plan.scale_mask[order])[0])


def test_background_render_applies_keyed_identity(test_model_path, tmp_path):
    """Renders evaluate their own depsgraph: the keyed identity of each rendered frame is applied
    (frame_change_pre) and the rendered body is Model.forward of that frame's parameters."""
    from atlas_addon.core import load_model

    model = load_model(test_model_path)
    rig = api.create_human(bpy.context, model=test_model_path)
    scene = bpy.context.scene
    a = rig.atlas
    for f, (s, e, k) in ((1, (-1.0, 0.0, -1.0)), (3, (2.0, 1.0, 1.5))):
        a.shape[0].value, a.expression[0].value, a.skeleton[0].value = s, e, k
        for path in ("atlas.shape[0].value", "atlas.expression[0].value", "atlas.skeleton[0].value"):
            rig.keyframe_insert(path, frame=f)
    scene.frame_set(1)
    seen = []

    def probe(scn, depsgraph=None):  # after our handlers: what the renderer evaluates
        if depsgraph is None or depsgraph.mode != "RENDER":
            return
        ev = rig.evaluated_get(depsgraph)
        p = character.get_params(ev, model)
        out = model.forward(p, correctives=True)
        got = mesh_io.evaluated_vertices(character.body_of(rig), depsgraph)
        seen.append((scn.frame_current, float(p.shape[0]), float(np.abs(got - out.vertices).max())))

    bpy.app.handlers.frame_change_post.append(probe)
    try:
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = scene.render.resolution_y = 16
        scene.frame_start, scene.frame_end = 1, 3
        scene.render.filepath = str(tmp_path / "f_")
        cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
        scene.collection.objects.link(cam)
        scene.camera = cam
        bpy.ops.render.render(animation=True)
    finally:
        bpy.app.handlers.frame_change_post.remove(probe)
    assert [f for f, _, _ in seen] == [1, 2, 3]
    assert seen[0][1] == pytest.approx(-1.0) and seen[2][1] == pytest.approx(2.0) and -1.0 < seen[1][1] < 2.0
    assert max(err for _, _, err in seen) <= TOL, seen
