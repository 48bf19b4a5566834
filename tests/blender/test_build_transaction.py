"""A build that fails at any stage leaves the scene as it was (rig/builder.py, "Transaction").

Failures are injected after each stage (so everything the build made so far must go), with and
without an existing character in the file (whose material and node group must stay), and come from
Blender itself with a model whose joint names Blender cannot hold.
"""

import bpy
import numpy as np
import pytest

from atlas_addon import api
from atlas_addon.core import load_model
from atlas_addon.core.errors import AtlasError, AtlasModelError
from atlas_addon.rig import builder

STAGE_NAMES = [name for name, _fn in builder.STAGES]


def _data_state() -> dict[str, frozenset]:
    """Every datablock of the file, by collection (session_uid: names can be reused)."""
    out = {}
    for attr in dir(bpy.data):
        coll = getattr(bpy.data, attr, None)
        if isinstance(coll, bpy.types.bpy_prop_collection) and attr not in ("window_managers", "screens", "workspaces"):
            out[attr] = frozenset(getattr(d, "session_uid", d.name) for d in coll)
    return out


def _ui_state():
    vl = bpy.context.view_layer
    active = vl.objects.active
    return (
        sorted(o.name for o in vl.objects.selected),
        active.name if active is not None else None,
        active.mode if active is not None else None,
    )


def _scene_with_a_cube():
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    cube.name = "Cube"
    return cube


class InjectedError(RuntimeError):
    pass


def _fail_after(stage: str, exc=InjectedError):
    def wrap(name, fn):
        if name != stage:
            return (name, fn)

        def failing(b):
            fn(b)
            raise exc(f"injected after {stage}")

        return (name, failing)

    return tuple(wrap(n, f) for n, f in builder.STAGES)


@pytest.mark.parametrize("existing", [False, True], ids=["fresh_file", "with_a_character"])
@pytest.mark.parametrize("stage", STAGE_NAMES)
def test_failure_after_each_stage_leaves_the_scene_as_it_was(test_model_path, monkeypatch, stage, existing):
    if existing:
        other = api.create_human(bpy.context, model=test_model_path, name="Other")
    _scene_with_a_cube()
    before, ui = _data_state(), _ui_state()
    monkeypatch.setattr(builder, "STAGES", _fail_after(stage))
    with pytest.raises(builder.BuildError, match=f"stage '{stage}'") as info:
        api.create_human(bpy.context, model=test_model_path, name="Failing")
    assert isinstance(info.value.__cause__, InjectedError)
    assert _data_state() == before
    assert _ui_state() == ui
    if existing:  # the other character is untouched and still exact
        model = api.model_of(other)
        bpy.context.view_layer.update()
        np.testing.assert_allclose(
            api.evaluated_vertices(other), model.forward(api.get_params(other)).vertices, atol=1e-5
        )


def test_typed_errors_pass_through_and_the_edit_mode_is_restored(test_model_path, monkeypatch):
    cube = _scene_with_a_cube()
    bpy.ops.object.mode_set(mode="EDIT")
    before, ui = _data_state(), _ui_state()
    assert ui[2] == "EDIT"
    monkeypatch.setattr(builder, "STAGES", _fail_after("edit_bones", AtlasError))
    with pytest.raises(AtlasError, match="injected") as info:
        api.create_human(bpy.context, model=test_model_path)
    assert type(info.value) is AtlasError  # not wrapped
    assert _data_state() == before and _ui_state() == ui and cube.mode == "EDIT"


def test_invalid_initial_parameters_leave_nothing_behind(test_model_path):
    _scene_with_a_cube()
    before, ui = _data_state(), _ui_state()
    model = load_model(test_model_path)
    with pytest.raises(AtlasError):
        api.create_human(bpy.context, model=test_model_path, params=api.Params(shape=np.ones(model.num_shape + 5)))
    assert _data_state() == before and _ui_state() == ui


def _model_with_long_joint_name(path):
    model = load_model(path, cache=False)  # a private copy: the cached model stays intact
    model.joint_names[3] = "j" * 60 + "_extra_long_l"  # 73 bytes: Blender keeps 63
    return model


def test_joint_names_blender_cannot_hold_are_refused_before_building(test_model_path):
    _scene_with_a_cube()
    before, ui = _data_state(), _ui_state()
    with pytest.raises(AtlasModelError, match="longer than Blender's 63 bytes"):
        api.create_human(bpy.context, model=_model_with_long_joint_name(test_model_path))
    assert _data_state() == before and _ui_state() == ui


def test_when_blender_itself_fails_on_the_names_the_build_rolls_back(test_model_path, monkeypatch):
    """Without the up-front check, Blender truncates the bone name and the build fails inside the
    edit-bone stage; the transaction still removes the half-built armature."""
    monkeypatch.setattr(builder.rp, "name_problems", lambda plan: [])
    _scene_with_a_cube()
    before, ui = _data_state(), _ui_state()
    with pytest.raises(builder.BuildError, match="stage 'edit_bones'"):
        api.create_human(bpy.context, model=_model_with_long_joint_name(test_model_path))
    assert _data_state() == before and _ui_state() == ui


def test_a_successful_build_still_selects_the_new_character(test_model_path):
    cube = _scene_with_a_cube()
    rig = api.create_human(bpy.context, model=test_model_path)
    assert bpy.context.view_layer.objects.active == rig and rig.select_get() and not cube.select_get()
    report = builder.BuildReport()
    api.create_human(bpy.context, model=test_model_path, report=report)
    assert list(report.timings) == STAGE_NAMES
