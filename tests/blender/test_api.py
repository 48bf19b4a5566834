"""atlas_addon.api: create, get/set, evaluation, presets, sampling, measurements, errors."""

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

from atlas_addon import api
from atlas_addon.core import Params, load_model
from atlas_addon.core.errors import AtlasError, AtlasModelError, ParamsError
from atlas_addon.core.measure import measure
from atlas_addon.core.testing import make_test_model


def test_get_set_round_trip(model_path, model, rng):
    rig = api.create_human(bpy.context, model=model_path)
    p = random_params(model, rng)
    api.set_params(rig, p)
    q = api.get_params(rig)
    assert q.allclose(p, atol=1e-6)
    assert np.allclose(np.array(rig.rotation_euler), p.global_rotation, atol=1e-6)
    assert np.allclose(np.array(rig.location), p.global_translation, atol=1e-6)
    api.set_params(rig, q.to_dict())  # dicts work too
    assert api.get_params(rig).allclose(q, atol=0)


def test_short_vectors_are_zero_padded_and_long_ones_rejected(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    api.set_params(rig, Params(shape=[1.0]))
    p = api.get_params(rig)
    assert p.shape[0] == 1.0 and not p.shape[1:].any()
    with pytest.raises(ParamsError):
        api.set_params(rig, Params(shape=np.ones(99)))


def test_pose_in_other_rotation_modes_is_read_back(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    model = api.model_of(rig)
    pb = rig.pose.bones[model.joint_names[7]]
    pb.rotation_mode = "QUATERNION"
    from mathutils import Euler

    pb.rotation_quaternion = Euler((0.3, -0.2, 0.5), "XYZ").to_quaternion()
    rig.update_tag()
    p = api.get_params(rig)
    np.testing.assert_allclose(p.pose[7], [0.3, -0.2, 0.5], atol=1e-6)
    out = model.forward(p, correctives=True)
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=1e-5)


def test_model_argument_forms(test_model_path, tmp_path):
    m = load_model(test_model_path)
    rig = api.create_human(bpy.context, model=m)  # a Model loaded from a file
    assert rig.atlas.model_path.endswith("atlas_test_model.npz")
    assert api.model_of(rig).num_joints == m.num_joints
    with pytest.raises(AtlasModelError, match="in memory"):
        api.create_human(bpy.context, model=make_test_model())
    with pytest.raises(AtlasError):
        api.create_human(bpy.context, model=str(tmp_path / "nope.npz"))


def test_presets_sampling_measurements(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path, preset="tall")
    model = api.model_of(rig)
    assert set(api.presets(rig)) == {"tall", "short"}
    np.testing.assert_allclose(api.get_params(rig).skeleton, model.presets["tall"].resolved(model).skeleton)
    a, b = api.sample(rig, seed=4), api.sample(rig, seed=4)
    assert a.allclose(b) and not a.allclose(api.sample(rig, seed=5))
    api.randomize(rig, seed=4)
    np.testing.assert_allclose(api.get_params(rig).shape, a.shape, atol=1e-6)
    assert rig.atlas.seed == 4 and rig.atlas.preset == ""
    m = api.measurements(rig)
    assert m == measure(model, api.get_params(rig))
    assert 1.0 < m.height < 2.5
    api.apply_preset(rig, "short")
    short = api.measurements(rig).height
    api.apply_preset(rig, "tall")
    assert short < api.measurements(rig).height
    with pytest.raises(ParamsError):
        api.apply_preset(rig, "nope")
    with pytest.raises(ParamsError):
        api.create_human(bpy.context, model=test_model_path, preset="nope")
    rig2 = api.create_human(bpy.context, model=test_model_path, seed=9)
    np.testing.assert_allclose(api.get_params(rig2).skeleton, model.sample_params(9).skeleton, atol=1e-6)


def test_bad_seeds_are_refused_before_anything_is_built(test_model_path):
    # seed 2**31 used to fail when stored on the character, after the build (a half-made scene)
    rig = api.create_human(bpy.context, model=test_model_path, seed=api.MAX_SEED)
    before = sorted(o.name for o in bpy.data.objects)
    for bad in (api.MAX_SEED + 1, -1, 1.5, "7", True):
        with pytest.raises(ParamsError) as info:
            api.create_human(bpy.context, model=test_model_path, seed=bad)
        assert info.value.field == "seed"
        with pytest.raises(ParamsError):
            api.randomize(rig, seed=bad)
    assert sorted(o.name for o in bpy.data.objects) == before
    assert rig.atlas.seed == api.MAX_SEED


def test_scene_argument_and_collection(test_model_path):
    scene = bpy.context.scene
    coll = bpy.data.collections.new("people")
    scene.collection.children.link(coll)
    rig = api.create_human(scene, model=test_model_path, collection=coll, name="Person")
    assert rig.name == "Person" and rig.name in coll.objects and api.body_of(rig).name in coll.objects


def test_evaluated_vertices_object_space(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    api.set_params(rig, Params(global_translation=[1.0, 0.0, 0.0]))
    w = api.evaluated_vertices(rig)
    o = api.evaluated_vertices(rig, world=False)
    np.testing.assert_allclose(w - o, np.tile([1.0, 0.0, 0.0], (w.shape[0], 1)), atol=1e-6)


def test_non_characters_are_rejected():
    ob = bpy.data.objects.new("x", None)
    bpy.context.scene.collection.objects.link(ob)
    with pytest.raises(AtlasError, match="not an ATLAS character"):
        api.get_params(ob)


def test_pose_preset_does_not_apply(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    pose = api.pose_preset(rig, "T_POSE")
    assert pose.any() and not api.get_params(rig).pose.any()
    api.reset_params(rig, ("pose",))
    with pytest.raises(ParamsError, match="wings"):
        api.reset_params(rig, ("wings",))


def test_create_from_edit_and_pose_mode(test_model_path):
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    rig = api.create_human(bpy.context, model=test_model_path)
    assert cube.mode == "OBJECT" and rig.mode == "OBJECT"
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="POSE")
    rig2 = api.create_human(bpy.context, model=test_model_path)
    assert rig2 != rig and len(rig2.data.bones) == len(rig.data.bones)
    assert bpy.context.view_layer.objects.active == rig2


def _snapshot(rig):
    """Everything set_params may touch: parameter properties, pose bones, the object, shape keys, the mesh."""
    a = rig.atlas
    keys = a.body.data.shape_keys.key_blocks
    return {
        "params": [[it.value for it in c] for c in (a.shape, a.expression, a.skeleton, a.attributes)],
        "bones": [
            (
                pb.name,
                pb.rotation_mode,
                tuple(pb.rotation_euler),
                tuple(pb.rotation_quaternion),
                tuple(pb.rotation_axis_angle),
                tuple(pb.location),
                tuple(pb.scale),
            )
            for pb in rig.pose.bones
        ],
        "object": (
            rig.rotation_mode,
            tuple(rig.rotation_euler),
            tuple(rig.rotation_quaternion),
            tuple(rig.location),
            tuple(rig.scale),
        ),
        "atlas": (a.preset, a.seed, a.correctives, a.model_path),
        "keys": [(kb.name, kb.value, kb.mute) for kb in keys],
    }


def _bad_inputs(model, good):
    nan, inf = float("nan"), float("inf")
    J = model.num_joints

    def edited(edit):
        p = good.copy()
        edit(p)
        return p

    yield "NaN pose", edited(lambda p: p.pose.__setitem__((5, 1), nan))
    yield "inf on joint 0", edited(lambda p: p.pose.__setitem__(0, inf))
    yield "NaN translation", edited(lambda p: p.global_translation.__setitem__(2, nan))
    yield "NaN rotation", edited(lambda p: p.global_rotation.__setitem__(0, nan))
    yield "NaN shape", edited(lambda p: p.shape.__setitem__(0, nan))
    yield "NaN skeleton", edited(lambda p: p.skeleton.__setitem__(0, nan))
    yield "inf attribute", edited(lambda p: p.skeletal_attributes.__setitem__(-1, -inf))
    yield "NaN expression", edited(lambda p: p.expression.__setitem__(0, nan))
    yield "string field", edited(lambda p: setattr(p, "shape", "abc"))
    yield "pose too long", edited(lambda p: setattr(p, "pose", np.zeros((J + 1, 3))))
    yield "shape too long", edited(lambda p: setattr(p, "shape", np.zeros(model.num_shape + 1)))
    yield "None", None
    yield "string", "abc"
    yield "list", [0.0, 1.0]
    d = good.to_dict()
    yield "dict NaN pose", dict(d, pose=[[nan, 0.0, 0.0]] * J)
    yield "dict ragged pose", dict(d, pose=[[0.0, 0.0, 0.0], [0.0]])
    yield "dict complex", dict(d, skeleton=[1j])
    yield "dict bool", dict(d, expression=[True])
    yield "dict unknown key", dict(d, betas=[1.0])


def test_set_params_validates_everything_before_writing_anything(model_path):
    """A NaN pose, an inf on joint 0, a NaN translation used to make all evaluated vertices non-finite and
    NaN identities were stored; wrong types raised raw errors half way through the writes."""
    rig = api.create_human(bpy.context, model=model_path)
    model = api.model_of(rig)
    good = random_params(model, np.random.default_rng(3))
    api.set_params(rig, good)
    bone = rig.pose.bones[model.joint_names[3]]
    bone.rotation_mode = "QUATERNION"  # set_params switches bones to XYZ: a failed call must not
    bone.rotation_quaternion = (0.9, 0.1, 0.2, 0.3)
    rig.rotation_mode = "AXIS_ANGLE"
    rig.update_tag()
    verts = api.evaluated_vertices(rig)  # evaluate first: drivers write driven bone locations back
    before = _snapshot(rig)
    assert np.isfinite(verts).all()
    for label, bad in _bad_inputs(model, good):
        with pytest.raises(ParamsError):
            api.set_params(rig, bad)
        assert _snapshot(rig) == before, label
    after = api.evaluated_vertices(rig)
    assert np.isfinite(after).all() and np.array_equal(after, verts)
    api.set_params(rig, good)  # and a good call still works
    assert rig.rotation_mode == "XYZ" and bone.rotation_mode == "XYZ"
    np.testing.assert_allclose(api.evaluated_vertices(rig), model.forward(good).vertices, atol=1e-5)
