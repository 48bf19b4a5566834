"""Deleted characters leave nothing behind; a damaged character is reported once, stays exact or is
switched off cleanly, and Repair Character rebuilds it (issue 8 item 9)."""

import logging

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

from atlas_addon import api, character
from atlas_addon.drivers.correctives import evaluator
from atlas_addon.drivers.correctives import sink as corrective_sink

TOL = 1e-5


@pytest.fixture
def corr_model_path(model_path, model):
    if not model.has_correctives:
        pytest.skip(f"model {model.name} has no correctives block")
    return model_path


def _update():
    bpy.context.view_layer.update()


def _error(rig, model) -> float:
    _update()
    return float(np.abs(api.evaluated_vertices(rig) - model.forward(api.get_params(rig)).vertices).max())


def _warnings(caplog, rig) -> list[str]:
    return [
        r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING and f"'{rig.name}'" in r.getMessage()
    ]


def _helpers():
    return [o for o in bpy.data.objects if o.name.startswith(corrective_sink.HELPER_PREFIX)]


@pytest.mark.parametrize("how", ["data_remove", "delete_operator"])
def test_deleting_characters_leaves_no_helpers_or_orphan_data(test_model_path, how):
    rigs = [api.create_human(bpy.context, model=test_model_path, name=f"C{i}") for i in range(2)]
    keep = api.create_human(bpy.context, model=test_model_path, name="Keep")
    assert len(_helpers()) == 3
    if how == "data_remove":
        for rig in rigs:
            body = character.body_of(rig)
            bpy.data.objects.remove(body)
            bpy.data.objects.remove(rig)
    else:
        for o in bpy.context.view_layer.objects:
            o.select_set(o in rigs or o.parent in rigs)
        assert bpy.ops.object.delete() == {"FINISHED"}
    _update()
    assert len(corrective_sink.orphan_helpers()) == 2  # what the UI's timer (and every load) removes
    removed = api.remove_orphans()
    assert removed >= 4  # two helper objects, their meshes (and the unused body meshes)
    assert [o.name for o in _helpers()] == [keep.atlas.corrective_helper.name]
    assert not [m for m in bpy.data.meshes if m.users == 0]
    assert api.problems(keep) == []


def test_orphans_saved_in_a_file_are_removed_on_load(test_model_path, tmp_path):
    rig = api.create_human(bpy.context, model=test_model_path, name="Gone")
    body = character.body_of(rig)
    bpy.data.objects.remove(body)
    bpy.data.objects.remove(rig)
    assert len(_helpers()) == 1
    path = str(tmp_path / "orphans.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert _helpers() == []


def test_remove_character(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path, name="Doomed")
    hat = bpy.data.objects.new("hat", None)
    bpy.context.scene.collection.objects.link(hat)
    hat.parent = rig
    n_meshes = len(bpy.data.meshes)
    assert api.remove_character(rig) >= 5
    assert "Doomed" not in bpy.data.objects and _helpers() == [] and "hat" in bpy.data.objects
    assert len(bpy.data.meshes) == n_meshes - 2 and not bpy.data.armatures


def test_wrong_helper_vertex_count_is_reported_once_stays_exact_and_repairs(corr_model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=corr_model_path, name="H")
    api.set_params(rig, random_params(model, rng))
    assert _error(rig, model) <= TOL and evaluator.sink_kind(rig) == "NODES"
    caplog.set_level(logging.WARNING, logger="atlas")
    rig.atlas.corrective_helper.data.vertices.add(5)
    for _ in range(3):
        rig.pose.bones[4].rotation_euler.x += 0.2
        assert _error(rig, model) <= TOL  # the shape-key sink takes over, exact
    said = _warnings(caplog, rig)
    assert len(said) == 1 and "vertices" in said[0], said
    assert evaluator.sink_kind(rig) == "SHAPE_KEY" and api.problems(rig)
    assert "corrective helper" in api.repair_character(rig)
    rig.pose.bones[4].rotation_euler.x += 0.2
    assert _error(rig, model) <= TOL and evaluator.sink_kind(rig) == "NODES" and api.problems(rig) == []


def test_body_pointer_at_the_rig_is_reported_once_and_repaired(model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=model_path, name="P")
    body = character.body_of(rig)
    caplog.set_level(logging.WARNING, logger="atlas")
    rig.atlas.body = rig
    assert character.body_of(rig) == body  # the child mesh is found
    for _ in range(3):
        api.set_params(rig, random_params(model, rng))
        assert _error(rig, model) <= TOL
    said = _warnings(caplog, rig)
    assert len(said) == 1 and "atlas.body" in said[0], said
    assert api.problems(rig)
    assert api.repair_character(rig) == ["body pointer"]
    assert rig.atlas.body == body and api.problems(rig) == []


def test_missing_armature_modifier_is_reported_once_and_repaired(model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=model_path, name="M")
    body = character.body_of(rig)
    caplog.set_level(logging.WARNING, logger="atlas")
    body.modifiers.remove(next(m for m in body.modifiers if m.type == "ARMATURE"))
    for _ in range(3):
        api.set_params(rig, random_params(model, rng))
        _update()
    if model.has_correctives:  # (the evaluator is what notices it on every update)
        said = _warnings(caplog, rig)
        assert len(said) == 1 and "Armature modifier" in said[0], said
    assert any("Armature" in p for p in api.problems(rig))
    assert "Armature modifier" in api.repair_character(rig)
    assert body.modifiers[-1].type == "ARMATURE"
    assert _error(rig, model) <= TOL and api.problems(rig) == []


def test_missing_key_switches_the_character_off_cleanly_and_repairs(model_path, model, rng, caplog):
    rig = api.create_human(bpy.context, model=model_path, name="K")
    body = character.body_of(rig)
    api.set_params(rig, random_params(model, rng))
    caplog.set_level(logging.WARNING, logger="atlas")
    body.shape_key_clear()  # the Key hosted every shape and attribute driver
    for _ in range(3):
        rig.pose.bones[2].rotation_euler.y += 0.1
        _update()  # never raises
    if model.has_correctives:
        said = _warnings(caplog, rig)
        assert len(said) == 1 and "shape keys" in said[0], said
    assert any("shape keys" in p for p in api.problems(rig))
    fixed = api.repair_character(rig)
    assert any("shape keys" in f for f in fixed) and any("drivers" in f for f in fixed)
    api.set_params(rig, random_params(model, rng))
    assert _error(rig, model) <= TOL and api.problems(rig) == []


def test_a_whole_character_has_no_problems_and_needs_no_repair(model_path, caplog):
    caplog.set_level(logging.WARNING, logger="atlas")
    rig = api.create_human(bpy.context, model=model_path)
    _update()
    assert api.problems(rig) == [] and api.repair_character(rig) == []
    assert not _warnings(caplog, rig)


def test_repair_operator(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    rig.atlas.body = rig
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.atlas.repair_character() == {"FINISHED"}
    assert api.problems(rig) == []
