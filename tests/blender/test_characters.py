"""Several characters per scene are independent; duplicating a character keeps it working."""

import bpy
import numpy as np
from atlas_bpy_helpers import random_params

from atlas_addon import api, character
from atlas_addon.drivers import native as drivers_native


def test_two_characters_are_independent(model_path, model, rng):
    a = api.create_human(bpy.context, model=model_path, name="A")
    b = api.create_human(bpy.context, model=model_path, name="B")
    assert a != b and character.body_of(a) != character.body_of(b)
    pa, pb = random_params(model, rng), random_params(model, rng)
    api.set_params(a, pa)
    api.set_params(b, pb)
    for rig in (a, b):
        out = model.forward(api.get_params(rig), correctives=True)
        np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=1e-5)
    vb = api.evaluated_vertices(b)
    a.atlas.shape[0].value = 3.0
    a.atlas.skeleton[0].value = -2.0
    np.testing.assert_array_equal(api.evaluated_vertices(b), vb)
    assert sorted(r.name for r in api.find_characters()) == ["A", "B"]


def test_duplicate_keeps_working(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path, name="Orig")
    api.set_params(rig, random_params(model, rng))
    body = character.body_of(rig)
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (rig, body))
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.object.duplicate() == {"FINISHED"}
    copy = next(o for o in bpy.context.selected_objects if o.type == "ARMATURE")
    assert copy != rig and character.is_rig(copy)
    cbody = character.body_of(copy)
    assert cbody is not None and cbody != body and cbody.data != body.data
    assert (
        copy.atlas.body == cbody
        and cbody.parent == copy
        and next(m for m in cbody.modifiers if m.type == "ARMATURE").object == copy
    )
    for fc in drivers_native.iter_character_drivers(copy, cbody.data.shape_keys):  # every target remapped
        for v in fc.driver.variables:
            assert v.targets[0].id in (copy, cbody.data.shape_keys), (fc.data_path, v.targets[0].id)
    v_orig = api.evaluated_vertices(rig)
    q = random_params(model, rng)
    api.set_params(copy, q)
    out = model.forward(api.get_params(copy), correctives=True)
    np.testing.assert_allclose(api.evaluated_vertices(copy), out.vertices, atol=1e-5)
    np.testing.assert_allclose(api.evaluated_joint_matrices(copy), out.joint_matrices, atol=1e-5)
    np.testing.assert_array_equal(api.evaluated_vertices(rig), v_orig)  # the original is untouched
