"""Operators: data changes with UNDO, typed errors are reported (never raised into Blender)."""

import bpy
import numpy as np
import pytest

from atlas_addon import api, character
from atlas_addon.core import naming, posing
from atlas_addon.operators import base as op_base
from atlas_addon.operators.character_ops import OPERATOR_CLASSES


def _rig():
    return character.active_rig(bpy.context)


def test_ids_and_options():
    for cls in OPERATOR_CLASSES:
        assert cls.bl_idname.startswith("atlas.")
        assert {"REGISTER", "UNDO"} <= cls.bl_options


def test_add_human_variants(test_model_path):
    assert bpy.ops.atlas.add_human(model_path=test_model_path) == {"FINISHED"}
    rig = _rig()
    assert character.is_rig(rig) and rig.atlas.model_path == test_model_path
    model = api.model_of(rig)
    assert not api.get_params(rig).skeleton.any()
    assert bpy.ops.atlas.add_human(model_path=test_model_path, preset="tall") == {"FINISHED"}
    tall = _rig()
    np.testing.assert_allclose(api.get_params(tall).skeleton, model.presets["tall"].resolved(model).skeleton, atol=1e-6)
    assert tall.atlas.preset == "tall"
    assert bpy.ops.atlas.add_human(model_path=test_model_path, use_random=True, seed=7) == {"FINISHED"}
    r = _rig()
    np.testing.assert_allclose(api.get_params(r).shape, model.sample_params(7).shape, atol=1e-6)
    assert len(api.find_characters()) == 3


def test_add_human_from_panel_settings(test_model_path):
    s = bpy.context.scene.atlas
    s.model_path = test_model_path
    s.use_random = True
    s.seed = 3
    assert bpy.ops.atlas.add_human(use_scene_settings=True) == {"FINISHED"}
    model = api.model_of(_rig())
    np.testing.assert_allclose(api.get_params(_rig()).skeleton, model.sample_params(3).skeleton, atol=1e-6)
    s.use_random = False
    s.preset = "short"
    assert bpy.ops.atlas.add_human(use_scene_settings=True) == {"FINISHED"}
    assert _rig().atlas.preset == "short"


def test_errors_are_reported_not_raised(tmp_path):
    """The operator reports the typed error and returns CANCELLED. (bpy.ops turns an ERROR report
    into a RuntimeError for Python callers; in the UI it is a message in the status bar.)"""
    op_base.RERAISE = False
    bad = tmp_path / "not_a_model.npz"
    bad.write_bytes(b"garbage")
    with pytest.raises(RuntimeError, match="not a zip archive"):
        bpy.ops.atlas.add_human(model_path=str(bad))
    with pytest.raises(RuntimeError, match="no such file"):
        bpy.ops.atlas.add_human(model_path=str(tmp_path / "missing.npz"))
    assert not api.find_characters()


def test_execute_returns_cancelled_and_reports(tmp_path):
    """Call execute() directly with a recording report(): no exception leaves the operator."""
    op_base.RERAISE = False
    from atlas_addon.operators.character_ops import ATLAS_OT_add_human

    class Fake(ATLAS_OT_add_human.__mro__[1]):  # the mixin only
        def __init__(self):
            self.reports = []
            self.preset, self.use_random, self.seed = "", False, 0
            self.model_path, self.use_scene_settings = str(tmp_path / "missing.npz"), False
            self.lod = ""

        def report(self, kind, msg):
            self.reports.append((kind, msg))

        run = ATLAS_OT_add_human.run

    op = Fake()
    assert op.execute(bpy.context) == {"CANCELLED"}
    assert op.reports and op.reports[0][0] == {"ERROR"} and "no such file" in op.reports[0][1]

    class Boom(Fake):
        def run(self, context):
            raise ZeroDivisionError("unexpected")

    op = Boom()
    assert op.execute(bpy.context) == {"CANCELLED"}
    assert "ZeroDivisionError" in op.reports[0][1]
    op_base.RERAISE = True
    with pytest.raises(ZeroDivisionError):
        Boom().execute(bpy.context)


def test_unknown_preset_is_an_error(test_model_path):
    op_base.RERAISE = False
    with pytest.raises(RuntimeError, match="no preset 'giant'"):
        bpy.ops.atlas.add_human(model_path=test_model_path, preset="giant")


def test_operators_need_a_character():
    assert not bpy.ops.atlas.reset_params.poll()
    assert not bpy.ops.atlas.pose_preset.poll()


def test_reset_groups(test_model_path, rng):
    from atlas_bpy_helpers import random_params

    bpy.ops.atlas.add_human(model_path=test_model_path)
    rig = _rig()
    model = api.model_of(rig)
    api.set_params(rig, random_params(model, rng))
    group = rig.atlas.attributes[0].group
    assert bpy.ops.atlas.reset_params(group="ATTRIBUTE_GROUP", name=group) == {"FINISHED"}
    p = api.get_params(rig)
    in_group = np.array([it.group == group for it in rig.atlas.attributes])
    assert not p.skeletal_attributes[in_group].any() and p.skeletal_attributes[~in_group].any()
    egroup = naming.expression_group(rig.atlas.expression[0].name)
    assert bpy.ops.atlas.reset_params(group="EXPRESSION_GROUP", name=egroup) == {"FINISHED"}
    for kind, field in (
        ("SHAPE", "shape"),
        ("SKELETON", "skeleton"),
        ("EXPRESSION", "expression"),
        ("ATTRIBUTES", "skeletal_attributes"),
        ("POSE", "pose"),
    ):
        assert bpy.ops.atlas.reset_params(group=kind) == {"FINISHED"}
        assert not getattr(api.get_params(rig), field).any(), kind
    assert api.get_params(rig).global_translation.any()
    assert bpy.ops.atlas.reset_params(group="ALL") == {"FINISHED"}
    assert not api.get_params(rig).global_translation.any()
    out = model.forward(api.get_params(rig), correctives=True)
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=1e-5)


def test_pose_presets_in_blender(test_model_path):
    bpy.ops.atlas.add_human(model_path=test_model_path, preset="tall")
    rig = _rig()
    model = api.model_of(rig)
    rig.location = (1.0, 2.0, 0.0)
    assert bpy.ops.atlas.pose_preset(kind="T_POSE") == {"FINISHED"}
    mats = api.evaluated_joint_matrices(rig)
    for chain in posing.arm_chains(model):
        d = mats[chain.lower, :3, 3] - mats[chain.upper, :3, 3]
        assert abs(d[2]) < 1e-5 * np.linalg.norm(d) + 1e-6 and abs(d[1]) < 1e-5  # horizontal, sideways
    assert tuple(rig.location) == (1.0, 2.0, 0.0)  # pose presets keep the transform
    assert bpy.ops.atlas.pose_preset(kind="A_POSE") == {"FINISHED"}
    mats = api.evaluated_joint_matrices(rig)
    chain = posing.arm_chains(model)[0]
    d = mats[chain.hand, :3, 3] - mats[chain.lower, :3, 3]
    assert np.degrees(np.arcsin(-d[2] / np.linalg.norm(d))) == pytest.approx(45.0, abs=1e-3)
    assert bpy.ops.atlas.pose_preset(kind="DEMO") == {"FINISHED"}
    assert api.get_params(rig).pose.any()
    assert bpy.ops.atlas.clear_pose() == {"FINISHED"}
    p = api.get_params(rig)
    assert not p.pose.any() and not p.global_translation.any()


def test_identity_operators(test_model_path):
    bpy.ops.atlas.add_human(model_path=test_model_path)
    rig = _rig()
    model = api.model_of(rig)
    rig.pose.bones[0].rotation_euler = (0.1, 0.2, 0.3)
    assert bpy.ops.atlas.randomize(seed=11) == {"FINISHED"}
    p = api.get_params(rig)
    np.testing.assert_allclose(p.skeleton, model.sample_params(11).skeleton, atol=1e-6)
    assert p.pose.any()  # pose kept
    assert bpy.ops.atlas.apply_preset(name="short") == {"FINISHED"}
    np.testing.assert_allclose(api.get_params(rig).skeleton, model.presets["short"].resolved(model).skeleton, atol=1e-6)
    assert bpy.ops.atlas.apply_preset(name="NONE") == {"FINISHED"}
    assert not api.get_params(rig).skeleton.any()
    assert bpy.ops.atlas.rebuild_drivers() == {"FINISHED"}


def test_operators_work_on_the_body_mesh_too(test_model_path):
    bpy.ops.atlas.add_human(model_path=test_model_path)
    rig = _rig()
    body = character.body_of(rig)
    bpy.context.view_layer.objects.active = body
    assert character.active_rig(bpy.context) == rig
    assert bpy.ops.atlas.pose_preset(kind="T_POSE") == {"FINISHED"}


def test_select_character(test_model_path):
    bpy.ops.atlas.add_human(model_path=test_model_path)
    rig = _rig()
    bpy.context.view_layer.objects.active = None
    assert bpy.ops.atlas.select_character(name=rig.name) == {"FINISHED"}
    assert bpy.context.view_layer.objects.active == rig


def test_modal_operators_step_report_and_clean_up():
    """The modal paths (no event loop in the bpy module, so driven here with a recording window
    manager): progress, status text, and timer/progress/status removed however the work ends."""
    from types import SimpleNamespace

    from atlas_addon.operators.base import ModalProgressMixin
    from atlas_addon.operators.corrective_ops import ATLAS_OT_bake_correctives
    from atlas_addon.operators.export_ops import ATLAS_OT_export_character

    calls = []

    class WM:
        def __getattr__(self, name):
            return lambda *args, **_kw: calls.append((name, *args)) or "timer"

    class WS:
        def status_text_set(self, text):
            calls.append(("status", text))

    ctx = SimpleNamespace(window_manager=WM(), workspace=WS(), window=object())

    def operator(cls, gen):
        class Op(ModalProgressMixin):
            modal = cls.modal

            def report(self, kind, msg):
                calls.append(("report", msg))

        op = Op()
        op._gen = gen
        assert op._begin_modal(ctx) == {"RUNNING_MODAL"}
        return op

    op = operator(ATLAS_OT_bake_correctives, iter([(0.5, None)]))
    assert op.modal(ctx, SimpleNamespace(type="TIMER")) == {"RUNNING_MODAL"}
    assert ("progress_update", 50) in calls and ("status", "Baking pose correctives: 50% (Esc to cancel)") in calls
    assert op.modal(ctx, SimpleNamespace(type="TIMER")) == {"FINISHED"}
    assert calls[-4:] == [
        ("event_timer_remove", "timer"),
        ("progress_end",),
        ("status", None),
        ("report", "Pose correctives baked"),
    ]
    calls.clear()
    op = operator(ATLAS_OT_export_character, (x for x in [(0.1, "writing", None)]))
    assert op.modal(ctx, SimpleNamespace(type="ESC")) == {"CANCELLED"}
    assert calls[-4:] == [
        ("event_timer_remove", "timer"),
        ("progress_end",),
        ("status", None),
        ("report", "Export cancelled"),
    ]
    assert op._timer is None
