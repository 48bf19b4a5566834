"""Duplicating characters never damages the original (issue 8 item 3).

Alt+D (linked duplicate) shares the body mesh and its Key between two characters: the handlers must
never write into a Key another character owns, and the copy becomes a character of its own (its own
mesh, Key, drivers and corrective helper) before the API reads or writes it. Shift+D copies are
independent anyway; duplicating only the body mesh gives a second body of the same rig.
"""

import logging

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

from atlas_addon import api, character
from atlas_addon.bridge import mesh_io
from atlas_addon.drivers import duplicates
from atlas_addon.drivers import native as drivers_native

TOL = 1e-5


def _duplicate(objs, linked: bool):
    vl = bpy.context.view_layer
    for o in vl.objects:
        o.select_set(o in objs)
    vl.objects.active = objs[0]
    before = set(bpy.data.objects)
    assert bpy.ops.object.duplicate(linked=linked) == {"FINISHED"}
    return [o for o in bpy.data.objects if o not in before]


def _error(rig, model, body=None) -> float:
    """Vertex error of ``body`` (default: the rig's own) against Model.forward of the rig's parameters,
    read without going through the API (which would repair a linked duplicate first)."""
    bpy.context.view_layer.update()
    body = body or character.body_of(rig)
    got = mesh_io.evaluated_vertices(body, bpy.context.evaluated_depsgraph_get())
    return float(np.abs(got - model.forward(character.get_params(rig, model)).vertices).max())


@pytest.mark.parametrize("linked", [True, False], ids=["alt_d", "shift_d"])
def test_duplicating_a_character_never_damages_the_original(model_path, model, rng, linked, caplog):
    rig = api.create_human(bpy.context, model=model_path, name="Orig")
    body = character.body_of(rig)
    api.set_params(rig, random_params(model, rng))
    assert _error(rig, model) <= TOL
    new = _duplicate([rig, body], linked)
    copy = next(o for o in new if o.type == "ARMATURE")
    assert (character.body_of(copy).data == body.data) == linked  # Alt+D shares the mesh (and its Key)
    # before anything repairs the copy, the original stays exact through updates and posing
    assert _error(rig, model) <= TOL
    rig.pose.bones[3].rotation_euler.x += 0.3
    rig.atlas.shape[0].value = 1.5
    assert _error(rig, model) <= TOL
    # the first API call on the copy makes it a character of its own, with a message
    caplog.set_level(logging.WARNING, logger="atlas")
    api.get_params(copy)
    said = [r.getMessage() for r in caplog.records if "linked duplicate" in r.getMessage()]
    assert len(said) == (1 if linked else 0)
    cbody = character.body_of(copy)
    assert character.is_rig(copy) and cbody != body and cbody.data != body.data
    assert cbody.data.shape_keys != body.data.shape_keys
    for fc in drivers_native.iter_character_drivers(copy, cbody.data.shape_keys):
        for v in fc.driver.variables:
            assert v.targets[0].id in (copy, cbody.data.shape_keys), (fc.data_path, v.targets[0].id)
    for fc in drivers_native.iter_character_drivers(rig, body.data.shape_keys):  # the original's untouched
        for v in fc.driver.variables:
            assert v.targets[0].id in (rig, body.data.shape_keys), (fc.data_path, v.targets[0].id)
    if model.has_correctives and linked:  # (a Shift+D copy uses the shape-key sink until repaired: exact too)
        helper = copy.atlas.corrective_helper
        assert helper is not None and helper.parent == copy and helper != rig.atlas.corrective_helper
    # both characters pose and shape independently and exactly
    for _ in range(3):
        api.set_params(copy, random_params(model, rng))
        api.set_params(rig, random_params(model, rng))
        assert _error(rig, model) <= TOL and _error(copy, model) <= TOL
    copy.atlas.shape[1].value = -2.0  # a slider of the copy moves the copy only
    copy.atlas.skeleton[0].value = 1.0
    copy.pose.bones[5].rotation_euler.z += 0.4
    v_orig = api.evaluated_vertices(rig)
    assert _error(copy, model) <= TOL and _error(rig, model) <= TOL
    np.testing.assert_array_equal(api.evaluated_vertices(rig), v_orig)
    assert not duplicates.make_independent(copy) and not duplicates.make_independent(rig)  # idempotent


@pytest.mark.parametrize("linked", [True, False], ids=["alt_d", "shift_d"])
def test_duplicating_only_the_body_gives_a_second_body_of_the_same_rig(model_path, model, rng, linked):
    rig = api.create_human(bpy.context, model=model_path, name="Orig")
    body = character.body_of(rig)
    api.set_params(rig, random_params(model, rng))
    (copy_body,) = _duplicate([body], linked)
    assert character.rig_of(copy_body) == rig and character.body_of(rig) == body
    for _ in range(3):
        api.set_params(rig, random_params(model, rng))
        assert _error(rig, model) <= TOL
        assert _error(rig, model, copy_body) <= TOL
    assert not duplicates.make_independent(rig)  # one rig: nothing to separate
