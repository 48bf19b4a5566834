"""ATLAS parameter sequences on characters: file -> keyframes -> file is exact, and Blender's
evaluated mesh at every frame equals Model.forward of that frame's parameters (with correctives)."""

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

from atlas_addon import api
from atlas_addon.core import load_model
from atlas_addon.core.errors import OutputError, SequenceFormatError, SequenceModelMismatchError
from atlas_addon.core.sequence import FIELDS, ParamsSequence
from atlas_addon.core.testing import make_test_model


def _sequence(model, rng, frames=4, identity=True):
    ident = random_params(model, rng)
    out = []
    for _ in range(frames):
        p = random_params(model, rng, pose_scale=0.35)
        if identity:
            p.shape, p.skeleton, p.skeletal_attributes = ident.shape, ident.skeleton, ident.skeletal_attributes
        out.append(p)
    include = FIELDS if identity else ("expression", "pose", "global_rotation", "global_translation")
    return ParamsSequence.from_frames(out, model, 24.0, frame_start=3, include=include)


def _state(rig):
    ad = rig.animation_data
    return (
        sorted(a.name for a in bpy.data.actions),
        ad.action.name if ad is not None and ad.action is not None else None,
        api.get_params(rig).stable_hash(),
    )


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_round_trip_exact_and_mesh_equals_forward(model_path, model, rng, tmp_path, suffix):
    seq = _sequence(model, rng)
    assert not seq.is_animated("shape") and seq.is_animated("pose")
    seq.save(tmp_path / f"in{suffix}")
    rig = api.create_human(bpy.context, model=model_path)
    res = api.load_params_sequence(rig, tmp_path / f"in{suffix}")
    assert (res.frame_start, res.frame_end) == (3, 6) and "pose" in res.animated and "shape" in res.constant
    assert not res.warnings  # random_params stays inside the property ranges
    out = api.save_params_sequence(rig, tmp_path / f"out{suffix}", 3, 6)
    back = ParamsSequence.load(tmp_path / f"out{suffix}")
    assert back.fps == 24.0 or bpy.context.scene.render.fps != 24
    assert back.frame_start == 3 and back.num_frames == 4 and back.model_fingerprint == seq.model_fingerprint
    assert set(back.fields) == set(seq.fields)
    for k, v in seq.fields.items():
        assert back.fields[k].shape == v.shape, k
        np.testing.assert_array_equal(back.fields[k], v, err_msg=k)  # bit for bit
    assert out.num_frames == 4
    worst = 0.0
    for i in range(seq.num_frames):
        bpy.context.scene.frame_set(seq.frame_start + i)
        verts = api.evaluated_vertices(rig)
        want = model.forward(seq.frame(i)).vertices  # with correctives
        worst = max(worst, float(np.abs(verts - want).max()))
    assert worst <= 1e-5, worst


def test_identity_optional_and_absent_fields_untouched(test_model_path, rng, tmp_path):
    model = load_model(test_model_path)
    seq = _sequence(model, rng, identity=True)
    seq.save(tmp_path / "s.npz")
    rig = api.create_human(bpy.context, model=test_model_path, seed=4)
    own = api.get_params(rig)
    res = api.load_params_sequence(rig, tmp_path / "s.npz", identity=False)
    assert set(res.skipped) == {"shape", "skeleton", "skeletal_attributes"}
    bpy.context.scene.frame_set(4)
    p = api.get_params(rig)
    np.testing.assert_array_equal(p.skeleton, own.skeleton)
    np.testing.assert_array_equal(p.shape, own.shape)
    np.testing.assert_array_equal(p.pose, seq.fields["pose"][1])
    # a pose-only sequence leaves expressions and the transform alone
    rig.atlas.expression[0].value = 0.7
    only = ParamsSequence(num_frames=2, fps=24, fields={"pose": seq.fields["pose"][:2]}, joint_names=model.joint_names)
    only.save(tmp_path / "pose.json")
    api.load_params_sequence(rig, tmp_path / "pose.json")
    bpy.context.scene.frame_set(2)
    assert api.get_params(rig).expression[0] == pytest.approx(0.7)
    # identity-free files saved from a character
    api.save_params_sequence(rig, tmp_path / "noid.npz", 1, 2, identity=False)
    assert not ParamsSequence.load(tmp_path / "noid.npz").has_identity


def test_wrong_model_and_bad_files_leave_the_character_alone(test_model_path, rng, tmp_path):
    model = load_model(test_model_path)
    rig = api.create_human(bpy.context, model=test_model_path)
    before = _state(rig)
    other = make_test_model(num_shape=3, num_skeleton=2)
    seq = _sequence(other, rng)
    seq.save(tmp_path / "other.npz")
    with pytest.raises(SequenceModelMismatchError, match="written for model"):
        api.load_params_sequence(rig, tmp_path / "other.npz")
    with pytest.raises(SequenceModelMismatchError, match="shape"):
        api.load_params_sequence(rig, tmp_path / "other.npz", allow_other_model=True)
    joints = ParamsSequence(num_frames=2, fps=30, fields={"pose": np.zeros((2, model.num_joints - 1, 3))})
    joints.save(tmp_path / "joints.npz")
    with pytest.raises(SequenceModelMismatchError, match=f"{model.num_joints - 1} joints"):
        api.load_params_sequence(rig, tmp_path / "joints.npz")
    (tmp_path / "trunc.npz").write_bytes((tmp_path / "other.npz").read_bytes()[:200])
    with pytest.raises(SequenceFormatError):
        api.load_params_sequence(rig, tmp_path / "trunc.npz")
    assert _state(rig) == before
    # same sizes, another fingerprint: refused unless allowed
    twin = _sequence(model, rng)
    twin.model_fingerprint = "0" * 24  # written for another version of the model
    twin.save(tmp_path / "twin.npz")
    with pytest.raises(SequenceModelMismatchError):
        api.load_params_sequence(rig, tmp_path / "twin.npz")
    assert _state(rig) == before
    assert api.load_params_sequence(rig, tmp_path / "twin.npz", allow_other_model=True).frame_end == 6


def test_unwritable_outputs(test_model_path, tmp_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="no such folder"):
        api.save_params_sequence(rig, tmp_path / "missing" / "s.npz", 1, 2)
    with pytest.raises(OutputError):
        api.save_params_sequence(rig, tmp_path / "file" / "s.npz", 1, 2)
    with pytest.raises(OutputError, match=r"\.npz or \.json"):
        api.save_params_sequence(rig, tmp_path / "s.txt", 1, 2)
    assert not list(tmp_path.glob("*.part"))


def test_operators(test_model_path, rng, tmp_path):
    model = load_model(test_model_path)
    rig = api.create_human(bpy.context, model=test_model_path)
    bpy.context.view_layer.objects.active = rig
    _sequence(model, rng).save(tmp_path / "s.json")
    assert bpy.ops.atlas.load_params_sequence(filepath=str(tmp_path / "s.json")) == {"FINISHED"}
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 3, 6
    assert bpy.ops.atlas.save_params_sequence(filepath=str(tmp_path / "o.npz")) == {"FINISHED"}
    back = ParamsSequence.load(tmp_path / "o.npz")
    np.testing.assert_array_equal(back.fields["pose"], ParamsSequence.load(tmp_path / "s.json").fields["pose"])
