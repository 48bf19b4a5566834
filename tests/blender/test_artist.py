"""Artist controls in Blender (issue 14): body by measurements, hand poses, levels of detail."""

import bpy
import numpy as np
import pytest
from test_panels import Recorder, _context

from atlas_addon import api, character
from atlas_addon.core import ParamsError, load_model
from atlas_addon.core import hands as core_hands
from atlas_addon.core import lod as core_lod
from atlas_addon.core.measure import measure, measurer_for
from atlas_addon.operators import base as op_base
from atlas_addon.ui import artist_panels, panels


def _update():
    bpy.context.view_layer.update()


def _draw(panel_cls, context):
    from types import SimpleNamespace

    self = SimpleNamespace(layout=Recorder())
    panel_cls.draw(self, context)
    return self.layout


@pytest.fixture
def body_path(default_body_path):
    """The default body: the test model has no fingers, hand basis or LODs (its own hands-panel case below)."""
    return default_body_path


@pytest.fixture
def body_model(body_path):
    model = load_model(body_path)
    assert model.lod_names and core_hands.hand_layout(model, "left") is not None
    return model


# ------------------------------------------------------------------------------------------------ measurements
def test_targets_are_set_up_at_creation(model_path, model):
    rig = api.create_human(bpy.context, model=model_path)
    names = [t.name for t in rig.atlas.measure_targets]
    assert names == list(measurer_for(model).names)
    now = measure(model, api.get_params(rig)).cm()
    assert all(abs(t.value - now[t.name]) < 0.051 and not t.use for t in rig.atlas.measure_targets)


def test_set_measurements(model_path, model):
    rig = api.create_human(bpy.context, model=model_path, preset=model.preset_names[0])
    p0 = api.get_params(rig)
    p0.pose[3] = (0.2, 0.1, -0.1)
    api.set_params(rig, p0)
    m0 = api.measurements(rig)
    rep = api.set_measurements(rig, height=100 * m0.height + 4.0, waist=100 * m0.waist - 3.0)
    assert rep.all_reached, rep.lines()
    m1 = api.measurements(rig)  # from Blender's (float32) parameters
    assert abs(m1.height - (m0.height + 0.04)) < 0.005 and abs(m1.waist - (m0.waist - 0.03)) < 0.005
    p1 = api.get_params(rig)
    np.testing.assert_allclose(p1.pose, p0.pose, atol=1e-6)  # pose kept
    np.testing.assert_allclose(api.evaluated_vertices(rig), model.forward(p1).vertices, atol=1e-5)
    with pytest.raises(ParamsError):
        api.set_measurements(rig, wingspan=200)
    with pytest.raises(ParamsError):
        api.set_measurements(rig, height=180, unit="inch")
    rep = api.set_measurements(rig, unit="m", height=m0.height)
    assert rep.all_reached


def test_solve_operator_with_undo_and_panel(model_path, model):
    rig = api.create_human(bpy.context, model=model_path, name="M")
    ctx = _context(rig)
    by_id = {c.bl_idname: c for c in panels.PANEL_CLASSES}
    lay = _draw(by_id["ATLAS_PT_measurements"], ctx)
    uses = lay.props("use")
    assert len(uses) == len(rig.atlas.measure_targets) and len(lay.props("value")) == len(uses)
    assert not bpy.ops.atlas.solve_measurements.poll()  # nothing ticked
    start = measure(model, api.get_params(rig))
    t = rig.atlas.measure_targets["height"]
    t.use, t.value = True, 100 * start.height + 5.0
    rig.atlas.measure_targets["hip"].use = True
    rig.atlas.measure_targets["hip"].value = 100 * start.hip + 2.0
    bpy.ops.ed.undo_push(message="before solve")
    assert bpy.ops.atlas.solve_measurements() == {"FINISHED"}
    rig = bpy.data.objects["M"]
    after = measure(model, api.get_params(rig))
    assert abs(after.height - start.height - 0.05) < 0.005 and abs(after.hip - start.hip - 0.02) < 0.005
    assert "reached" in rig.atlas.measure_report
    lay = _draw(by_id["ATLAS_PT_measurements"], ctx)
    assert any("reached" in x for x in lay.labels())
    bpy.ops.ed.undo_push(message="atlas.solve_measurements")  # what the UI does after an UNDO operator
    assert bpy.ops.ed.undo() == {"FINISHED"}
    rig = bpy.data.objects["M"]
    back = measure(model, api.get_params(rig))
    assert back.height == pytest.approx(start.height, abs=1e-5)
    # out of reach: the operator reports a warning and still applies the closest body
    rig.atlas.measure_targets["height"].value = 400.0
    assert bpy.ops.atlas.solve_measurements() == {"FINISHED"}
    rig = bpy.data.objects["M"]
    assert "out of reach" in rig.atlas.measure_report or "outside" in rig.atlas.measure_report
    # targets from current
    assert bpy.ops.atlas.measure_targets_from_current() == {"FINISHED"}
    now = measure(model, api.get_params(rig)).cm()
    assert bpy.data.objects["M"].atlas.measure_targets["waist"].value == pytest.approx(now["waist"], abs=0.051)


def test_operator_reports_errors(model_path):
    rig = api.create_human(bpy.context, model=model_path)
    rig.atlas.measure_targets.clear()  # e.g. a character from an older file
    op_base.RERAISE = False
    lay = _draw(next(c for c in panels.PANEL_CLASSES if c.bl_idname == "ATLAS_PT_measurements"), _context(rig))
    assert any(o.idname == "atlas.measure_targets_from_current" for o in lay.operators())
    with pytest.raises(ParamsError):  # fills the targets again, but none is ticked
        api.solve_to_targets(rig)
    assert len(rig.atlas.measure_targets) > 0 and not bpy.ops.atlas.solve_measurements.poll()
    t = rig.atlas.measure_targets["waist"]
    t.use, t.value = True, 0.0  # not a plausible body measurement: reported, nothing changes
    before = api.get_params(rig)
    with pytest.raises(RuntimeError, match="not a plausible body measurement"):  # reported as an error
        bpy.ops.atlas.solve_measurements()
    assert api.get_params(rig).allclose(before)


# ------------------------------------------------------------------------------------------------ hands
def test_hand_presets_write_bones_and_correctives_follow(body_path, body_model):
    model = body_model
    rig = api.create_human(bpy.context, model=body_path, preset="average_male")
    assert len(rig.atlas.hand_left) == model.hand_pca("left")[2].shape[0] == 9
    pose = api.hand_pose(rig, "left", "fist")
    p = api.get_params(rig)
    lay = core_hands.hand_layout(model, "left")
    j = list(lay.joints)
    want = core_hands.preset_pose(model, "left", "fist", p)
    np.testing.assert_allclose(p.pose[j], want[j], atol=1e-6)
    assert np.all(p.pose[list(core_hands.hand_layout(model, "right").joints)] == 0)
    np.testing.assert_allclose(pose, p.pose, atol=1e-6)
    _update()
    got = api.evaluated_vertices(rig)
    np.testing.assert_allclose(got, model.forward(p, correctives=True).vertices, atol=2e-5)
    off = api.corrective_offsets(rig)
    np.testing.assert_allclose(off, model.forward(p, correctives=True).correctives, atol=1e-5)
    # the sliders now show the fist's projection (no bone writes)
    c = np.array([it.value for it in rig.atlas.hand_left])
    np.testing.assert_allclose(c, core_hands.project_to_basis(model, "left", p.pose), atol=1e-5)
    # half way back to relaxed
    api.hand_pose(rig, "left", "relaxed", amount=0.5)
    q = api.get_params(rig)
    rel = core_hands.preset_pose(model, "left", "relaxed", q)
    np.testing.assert_allclose(q.pose[j], 0.5 * (p.pose[j] + rel[j]), atol=1e-5)


def test_hand_sliders_and_keys(body_path, body_model):
    model = body_model
    rig = api.create_human(bpy.context, model=body_path)
    scene = bpy.context.scene
    rig.atlas.hand_right[0].value = 1.5  # the update writes the right hand's bones
    p = api.get_params(rig)
    want = core_hands.hand_pose_from_coefficients(model, "right", [1.5])
    joints = core_hands.hand_basis(model, "right")[0]
    np.testing.assert_allclose(p.pose[joints], want[joints], atol=1e-6)
    # key at frame 1, another pose at frame 20: playback interpolates the bones (and correctives follow)
    scene.frame_set(1)
    assert api.key_hand_pose(rig, "right") == len(joints)
    api.hand_pose(rig, "right", "open", key=True, frame=20)
    scene.frame_set(20)
    p20 = api.get_params(rig)
    np.testing.assert_allclose(p20.pose[joints], core_hands.preset_pose(model, "right", "open")[joints], atol=1e-5)
    scene.frame_set(1)
    np.testing.assert_allclose(api.get_params(rig).pose[joints], want[joints], atol=1e-5)
    assert rig.animation_data is not None and rig.animation_data.action is not None
    scene.frame_set(10)
    _update()
    pm = api.get_params(rig)
    np.testing.assert_allclose(api.evaluated_vertices(rig), model.forward(pm, correctives=True).vertices, atol=2e-5)


def test_hand_operators_mirror_and_panel(body_path, body_model):
    model = body_model
    rig = api.create_human(bpy.context, model=body_path, name="H")
    assert bpy.ops.atlas.hand_pose(side="LEFT", pose="PINCH") == {"FINISHED"}
    assert bpy.ops.atlas.hand_mirror(source="LEFT") == {"FINISHED"}
    p = api.get_params(rig)
    jm = model.mirror()[1]
    lj = list(core_hands.hand_layout(model, "left").joints)
    np.testing.assert_allclose(p.pose[jm[lj]], p.pose[lj] * core_hands.MIRROR, atol=1e-6)
    assert bpy.ops.atlas.hand_pose(side="BOTH", pose="REST") == {"FINISHED"}
    assert np.abs(api.get_params(rig).pose).max() < 1e-9
    assert bpy.ops.atlas.hand_pose(side="RIGHT", pose="MEAN") == {"FINISHED"}
    joints = core_hands.hand_basis(model, "right")[0]
    np.testing.assert_allclose(api.get_params(rig).pose[joints], core_hands.hand_basis(model, "right")[1], atol=1e-6)
    assert bpy.ops.atlas.hand_key(side="BOTH") == {"FINISHED"}
    ctx = _context(rig)
    lay = _draw(artist_panels.ATLAS_PT_hands, ctx)
    ops = [o for o in lay.operators() if o.idname == "atlas.hand_pose"]
    assert len(ops) == 2 * (len(core_hands.PRESETS) + 1)
    assert {o.pose for o in ops} == {p.upper() for p in core_hands.PRESETS} | {"REST"}
    rig.atlas.show_hand_basis = True
    assert len(_draw(artist_panels.ATLAS_PT_hands, ctx).props("value")) == 18


def test_hands_panel_without_fingers(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    lay = _draw(artist_panels.ATLAS_PT_hands, _context(rig))
    assert any("No fingers" in t for t in lay.labels())
    with pytest.raises(Exception):  # noqa: B017 - AtlasError from the rig layer
        api.hand_pose(rig, "left", "fist")


# ------------------------------------------------------------------------------------------------ levels of detail
def _lod_parity(rig, model, name):
    p = api.get_params(rig)
    lod = core_lod.lod_mesh(model, name)
    got = api.evaluated_vertices(rig)
    want = lod.map(model.forward(p, correctives=True).vertices.astype(np.float64))
    return got, want


def test_lod_switch_and_parity(model_path, model, rng):
    from atlas_bpy_helpers import random_params

    rig = api.create_human(bpy.context, model=model_path)
    p = random_params(model, rng)
    api.set_params(rig, p)
    body = character.body_of(rig)
    for name in model.lod_names:
        api.set_lod(rig, name)
        assert api.lod(rig) == name and len(body.data.vertices) == core_lod.lod_mesh(model, name).num_vertices
        _update()
        got, want = _lod_parity(rig, model, name)
        # exact for a vertex-subset LOD; blended skin weights cost a few mm on decimated ones
        exact = np.all(core_lod.lod_mesh(model, name).weights.max(axis=1) > 1 - 1e-6)
        assert np.abs(got - want).max() < (2e-5 if exact else 6e-3), name
        # shape sliders still drive the LOD's shape keys; the drivers moved to its Key
        rig.atlas.shape[0].value += 0.5
        _update()
        got, want = _lod_parity(rig, model, name)
        assert np.abs(got - want).max() < (2e-5 if exact else 6e-3), name
        assert body.data.uv_layers and len(body.data.uv_layers[0].uv) == 3 * len(body.data.polygons)
        faces = model.lod(name)[0]
        if faces.shape[0] > 1:  # (the synthetic test model's LOD is a vertex subset without faces)
            assert len(body.data.polygons) == faces.shape[0]
        assert api.problems(rig) == []  # a LOD body is whole (its vertex count is the LOD's)
    # repair on a LOD: a deleted shape key comes back mapped onto the LOD
    key = body.data.shape_keys
    name0 = key.key_blocks[1].name
    body.shape_key_remove(key.key_blocks[name0])
    fixed = api.repair_character(rig)
    assert any("shape keys" in f for f in fixed) and name0 in body.data.shape_keys.key_blocks
    _update()
    got, want = _lod_parity(rig, model, model.lod_names[-1])
    exact = np.all(core_lod.lod_mesh(model, model.lod_names[-1]).weights.max(axis=1) > 1 - 1e-6)
    assert np.abs(got - want).max() < (2e-5 if exact else 6e-3)
    api.set_lod(rig, "full")
    assert api.lod(rig) == "" and len(body.data.vertices) == model.num_vertices
    _update()
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=2e-5
    )
    with pytest.raises(Exception):  # noqa: B017
        api.set_lod(rig, "nonexistent")
    assert len(body.data.vertices) == model.num_vertices  # a failed switch changes nothing


def test_lod_at_creation_operator_undo_and_reload(model_path, model, tmp_path):
    name = model.lod_names[-1]
    scene = bpy.context.scene
    scene.atlas.model_path = model_path
    scene.atlas.lod = name
    assert bpy.ops.atlas.add_human(use_scene_settings=True) == {"FINISHED"}
    rig = bpy.context.view_layer.objects.active
    rig_name = rig.name
    assert rig.atlas.lod == name
    n_lod = len(character.body_of(rig).data.vertices)
    bpy.ops.ed.undo_push(message="lod")
    assert bpy.ops.atlas.set_lod(lod="FULL") == {"FINISHED"}
    assert len(character.body_of(bpy.context.view_layer.objects.active).data.vertices) == model.num_vertices
    bpy.ops.ed.undo_push(message="atlas.set_lod")
    assert bpy.ops.ed.undo() == {"FINISHED"}
    rig = bpy.data.objects[rig_name]
    assert rig.atlas.lod == name and len(character.body_of(rig).data.vertices) == n_lod
    path = tmp_path / "lod.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    rig = next(o for o in bpy.data.objects if character.is_rig(o))
    rig.atlas.skeleton[0].value = 1.0
    _update()
    got, want = _lod_parity(rig, model, name)
    assert np.abs(got - want).max() < 6e-3
    lay = _draw(next(c for c in panels.PANEL_CLASSES if c.bl_idname == "ATLAS_PT_main"), _context(rig))
    assert any(e.kind == "operator_menu_enum" for e in lay.log)


def test_lod_live_correctives(body_path, body_model):
    model = body_model
    rig = api.create_human(bpy.context, model=body_path, lod="notoes")
    api.hand_pose(rig, "left", "fist")
    p = api.get_params(rig)
    p.pose[model.joint_index("elbow_l")] = (1.2, 0.0, 0.0)
    api.set_params(rig, p)
    _update()
    lod = core_lod.lod_mesh(model, "notoes")
    off = api.corrective_offsets(rig)
    np.testing.assert_allclose(off, lod.map(model.forward(p, correctives=True).correctives), atol=1e-5)
    got, want = _lod_parity(rig, model, "notoes")
    assert np.abs(got - want).max() < 2e-5
