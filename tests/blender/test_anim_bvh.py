"""BVH onto ATLAS characters through Blender's bundled importer and exporter (docs/animation.md)."""

import json

import bpy
import numpy as np
import pytest
from mathutils import Matrix, Quaternion

from atlas_addon import api, character
from atlas_addon.anim import bvh as anim_bvh
from atlas_addon.core import Params, load_model
from atlas_addon.core import bvh as core_bvh
from atlas_addon.core.errors import BvhFormatError, BvhMappingError, JointMapError
from atlas_addon.core.motion_testing import CMU_TEST_NAMES, tposed_source
from atlas_addon.core.rotation import euler_xyz_to_matrix
from atlas_addon.operators import anim_ops

DEFAULT_CMU = {
    "pelvis": "Hips",
    "spine_01": "LowerBack",
    "spine_02": "Spine",
    "spine_04": "Spine1",
    "neck_01": "Neck",
    "neck_03": "Neck1",
    "head": "Head",
    "clavicle_l": "LeftShoulder",
    "shoulder_l": "LeftArm",
    "elbow_l": "LeftForeArm",
    "wrist_l": "LeftHand",
    "clavicle_r": "RightShoulder",
    "shoulder_r": "RightArm",
    "elbow_r": "RightForeArm",
    "wrist_r": "RightHand",
    "hip_l": "LeftUpLeg",
    "knee_l": "LeftLeg",
    "talocrural_l": "LeftFoot",
    "ball_l": "LeftToeBase",
    "hip_r": "RightUpLeg",
    "knee_r": "RightLeg",
    "talocrural_r": "RightFoot",
    "ball_r": "RightToeBase",
}


@pytest.fixture
def tmodel(test_model_path):
    """The synthetic test model (sources named after its joints are built on it)."""
    return load_model(test_model_path)


def _angle_between(a, b):
    c = np.sum(a * b, axis=-1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _rotation_angle(ra, rb):
    c = (np.trace(np.swapaxes(ra, -1, -2) @ rb, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _animate(rig, poses, first=1):
    for f, pose in enumerate(poses):
        p = api.get_params(rig)
        p.pose = pose
        api.set_params(rig, p, transform=False)
        for pb in rig.pose.bones:
            pb.keyframe_insert("rotation_euler", frame=first + f)


def _export(obj, path, f0, f1):
    for o in bpy.context.view_layer.objects:
        o.select_set(o is obj)
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.export_anim.bvh(filepath=str(path), frame_start=f0, frame_end=f1) == {"FINISHED"}


def _scene_state(rig):
    ad = rig.animation_data
    return {
        "objects": sorted(o.name for o in bpy.data.objects),
        "actions": sorted(a.name for a in bpy.data.actions),
        "scenes": sorted(s.name for s in bpy.data.scenes),
        "armatures": sorted(a.name for a in bpy.data.armatures),
        "action": ad.action.name if ad is not None and ad.action is not None else None,
        "pose": api.get_params(rig).pose.round(7).tolist(),
        "location": tuple(round(x, 7) for x in rig.location),
        "frame_end": bpy.context.scene.frame_end,
    }


def _joint_positions(rig):
    return api.evaluated_joint_matrices(rig)[:, :3, 3]


def test_blender_export_onto_another_identity_reproduces_joint_rotations(model_path, model, tmp_path):
    """ATLAS character -> Blender's BVH exporter -> a character of another identity: same rotations."""
    src = api.create_human(bpy.context, model=model_path, seed=1, name="Src")
    rng = np.random.default_rng(4)
    F = 5
    poses = rng.normal(0, 0.3, (F, model.num_joints, 3))
    _animate(src, poses)
    path = tmp_path / "atlas.bvh"
    _export(src, path, 1, F)
    dst = api.create_human(bpy.context, model=model_path, seed=9, name="Dst")
    dst.location = (2.0, 0.0, 0.0)
    res = api.import_bvh(dst, path, bake=False)
    assert res.map_name == "atlas" and len(res.mapped) == model.num_joints
    assert res.plan["rest_reference"] == "template"
    assert not res.unmapped_atlas_joints and not res.unused_source_joints
    assert (res.frame_start, res.frame_end) == (1, F) and not res.resampled
    assert dst.animation_data.action.name == res.action
    worst = 0.0
    for f in range(F):
        bpy.context.scene.frame_set(f + 1)
        got = euler_xyz_to_matrix(api.get_params(dst).pose)
        worst = max(worst, float(_rotation_angle(got, euler_xyz_to_matrix(poses[f])).max()))
    assert worst <= 0.5, worst
    # the motion is relative to where the character stood (its placement is kept)
    assert dst.location.x == pytest.approx(2.0, abs=1e-6)
    # the temporary armature, its action and scene are gone
    assert [s.name for s in bpy.data.scenes] == ["Scene"]
    assert len(bpy.data.armatures) == 2


def _source_rig(name, rest, parents, deltas, root, rng):
    """A Blender armature with bones along +Z and random rolls (rest heads ``rest``), posed so that
    each bone's world rotation relative to its rest is ``deltas[f, i]`` and the root head is ``root[f]``."""
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    names = [f"b{i:02d}_{rng.integers(1000)}" for i in range(len(parents))]
    for i, n in enumerate(names):
        eb = data.edit_bones.new(n)
        eb.head = rest[i]
        eb.tail = rest[i] + np.array([0.0, 0.0, 0.08])
        eb.roll = float(rng.uniform(-np.pi, np.pi))
        if parents[i] >= 0:
            eb.parent = data.edit_bones[names[parents[i]]]
    bpy.ops.object.mode_set(mode="OBJECT")
    rest_rot = [np.array(data.bones[n].matrix_local.to_3x3()) for n in names]
    for f in range(deltas.shape[0]):
        for i, n in enumerate(names):
            pb = obj.pose.bones[n]
            pb.rotation_mode = "QUATERNION"
            d_parent = deltas[f, parents[i]] if parents[i] >= 0 else np.eye(3)
            basis = rest_rot[i].T @ d_parent.T @ deltas[f, i] @ rest_rot[i]
            pb.rotation_quaternion = Matrix(basis.tolist()).to_quaternion()
            pb.keyframe_insert("rotation_quaternion", frame=f + 1)
            if parents[i] < 0:
                pb.location = rest_rot[i].T @ (root[f] - rest[i])
                pb.keyframe_insert("location", frame=f + 1)
    return obj, names


def test_other_rest_frames_and_names_through_a_json_map(test_model_path, tmp_path):
    """A T-posed source whose bones point along +Z with random rolls, other names (a JSON map):
    world-space limb directions of the retargeted character match the source's."""
    model = load_model(test_model_path)
    rng = np.random.default_rng(7)
    src = tposed_source(model, None, frames=5, twist=0.4, seed=3)
    obj, names = _source_rig("Foreign", src.rest, src.parents, src.deltas, src.root, rng)
    assert Quaternion(obj.pose.bones[names[3]].rotation_quaternion).angle > 0  # really posed
    path = tmp_path / "foreign.bvh"
    _export(obj, path, 1, 5)
    jmap = {"name": "foreign", "joints": {model.joint_names[j]: names[i] for i, j in enumerate(src.joints)}}
    (tmp_path / "foreign.json").write_text(json.dumps(jmap))
    dst = api.create_human(bpy.context, model=test_model_path, name="Dst")
    res = api.import_bvh(dst, path, mapping=str(tmp_path / "foreign.json"), bake=False)
    assert res.map_name == "foreign" and res.unmapped_atlas_joints == ["root"]
    assert res.plan["axes"] == np.eye(3).astype(int).tolist()
    worst = 0.0
    for f in range(5):
        bpy.context.scene.frame_set(f + 1)
        pos = _joint_positions(dst)
        for j, k in src.limb_pairs():
            worst = max(worst, float(_angle_between(pos[k] - pos[j], src.reference[f, k] - src.reference[f, j])))
    assert worst <= 1.0, worst


def test_root_motion_scales_with_leg_length(test_model_path, tmodel, tmp_path):
    shift = np.array([[0.25 * f, -0.1 * f, 0.02 * f] for f in range(6)])
    src = tposed_source(tmodel, tmp_path / "walk.bvh", root_shift=shift)  # 30 fps
    bpy.context.scene.render.fps = 30
    short = api.create_human(bpy.context, model=test_model_path, name="Short")
    long_legs = Params(skeletal_attributes=np.full(tmodel.num_attributes, 0.3))
    tall = api.create_human(bpy.context, model=test_model_path, name="Tall", params=long_legs)
    r1 = api.import_bvh(short, tmp_path / "walk.bvh", bake=False)
    r2 = api.import_bvh(tall, tmp_path / "walk.bvh", bake=False)
    assert r1.map_name == "cmu" and r1.plan["axes"] == [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # Y up detected
    ratio = r2.plan["target_leg_m"] / r1.plan["target_leg_m"]
    assert ratio > 1.05
    pel = tmodel.joint_index("pelvis")
    p1, p2 = [], []
    for f in range(6):
        bpy.context.scene.frame_set(f + 1)
        p1.append(_joint_positions(short)[pel])
        p2.append(_joint_positions(tall)[pel])
    d1 = np.array(p1) - p1[0]
    d2 = np.array(p2) - p2[0]
    np.testing.assert_allclose(d1, src.root - src.root[0], atol=2e-5)  # same legs as the source: 1:1
    np.testing.assert_allclose(d2, ratio * d1, atol=2e-5)
    r3 = api.import_bvh(tall, tmp_path / "walk.bvh", scale_root=False, bake=False)
    assert r3.plan["position_scale"] == pytest.approx(0.01)  # centimetres, not scaled
    p3 = []
    for f in range(6):
        bpy.context.scene.frame_set(f + 1)
        p3.append(_joint_positions(tall)[pel])
    np.testing.assert_allclose(np.array(p3) - p3[0], d1, atol=2e-5)


def test_blenders_importer_agrees_with_the_core_reader(test_model_path, tmodel, tmp_path):
    tposed_source(tmodel, tmp_path / "s.bvh", root_shift=np.zeros((6, 3)) + [0.1, 0.2, 0.0])
    b = core_bvh.read_bvh(tmp_path / "s.bvh")
    rot, pos = core_bvh.bvh_forward(b)
    tmp = anim_bvh._TempArmature(bpy.context, str(tmp_path / "s.bvh"))
    try:
        lookup = anim_bvh._bone_lookup(tmp.armature, b.names)
        r, p = tmp.sample(np.arange(1, 7))
    finally:
        tmp.close()
    # Blender stores the keys and evaluates the chain in float32: ~1e-5 over 5 levels (0.001°)
    np.testing.assert_allclose(r[:, lookup], rot, atol=5e-5)
    np.testing.assert_allclose(p[:, lookup], pos, atol=1e-5 * 200)  # float32, positions in cm
    assert [s.name for s in bpy.data.scenes] == ["Scene"] and not bpy.data.armatures


@pytest.mark.parametrize("model_path", ["default_body"], indirect=True)
def test_cmu_and_mixamo_names_on_the_default_body(model_path, model, tmp_path):
    mixamo = {k: v for k, v in DEFAULT_CMU.items() if k not in ("spine_01", "spine_02", "spine_04", "neck_03")}
    mixamo.update({"spine_01": "Spine", "spine_02": "Spine1", "spine_04": "Spine2"})
    for side, word in (("l", "Left"), ("r", "Right")):
        for finger in ("Thumb", "Index", "Middle"):
            for k in (1, 2, 3):
                mixamo[f"{finger.lower()}_0{k}_{side}"] = f"{word}Hand{finger}{k}"
    mixamo = {k: f"mixamorig:{v}" for k, v in mixamo.items()}
    rig = api.create_human(bpy.context, model=model_path, preset=model.preset_names[0])
    bpy.context.scene.render.fps = 30  # the sources' rate: frames match one to one
    for style, names in (("cmu", DEFAULT_CMU), ("mixamo", mixamo)):
        names = {k: names[k] for k in model.joint_names if k in names}
        src = tposed_source(
            model,
            tmp_path / f"{style}.bvh",
            names=names,
            frames=4,
            pose_scale=0.25,
            params=api.get_params(rig),
            positions_on_all=style == "mixamo",  # Mixamo files have position channels on every joint
        )
        res = api.import_bvh(rig, tmp_path / f"{style}.bvh", bake=False)
        assert res.plan["rest_reference"] == "identity" and not res.resampled
        assert res.map_name == style, (style, res.map_name)
        assert len(res.mapped) == len(names) and not res.unused_source_joints
        assert "spine_03" in res.unmapped_atlas_joints and "index_meta_l" in res.unmapped_atlas_joints
        assert ("index_01_l" in res.mapped) == (style == "mixamo")
        worst = 0.0
        for f in range(4):
            bpy.context.scene.frame_set(f + 1)
            pos = _joint_positions(rig)
            ref = src.reference[f]
            for j, k in src.limb_pairs():
                worst = max(worst, float(_angle_between(pos[k] - pos[j], ref[k] - ref[j])))
        assert worst <= 1.0, (style, worst)


def test_frame_range_and_rate(test_model_path, tmodel, tmp_path):
    tposed_source(tmodel, tmp_path / "fast.bvh", frames=13, frame_time=1 / 60)
    rig = api.create_human(bpy.context, model=test_model_path)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    r = api.import_bvh(rig, tmp_path / "fast.bvh", frame_start=10, bake=False)
    assert r.resampled and (r.frame_start, r.frame_end) == (10, 16)  # 12 intervals at 60 fps = 6 at 30 fps
    assert scene.frame_end >= 16
    r = api.import_bvh(rig, tmp_path / "fast.bvh", rate="FRAMES", frames=(3, 8), bake=False)
    assert (r.frame_start, r.frame_end) == (1, 6) and r.source_frames == (3, 8) and not r.resampled
    r = api.import_bvh(rig, tmp_path / "fast.bvh", rate="SET_SCENE", bake=False)
    assert scene.render.fps / scene.render.fps_base == pytest.approx(60.0, rel=1e-4) and r.num_frames == 13
    with pytest.raises(Exception, match="outside"):
        api.import_bvh(rig, tmp_path / "fast.bvh", frames=(5, 40), bake=False)


def test_correctives_are_baked_and_the_mesh_matches_the_model(test_model_path, tmodel, tmp_path):
    tposed_source(tmodel, tmp_path / "m.bvh", frames=4)
    rig = api.create_human(bpy.context, model=test_model_path, seed=2)
    res = api.import_bvh(rig, tmp_path / "m.bvh")
    assert rig.atlas.correctives_baked and res.baked_keys >= 1
    for f in (res.frame_start, res.frame_end):  # live correctives pause while baked: the bake is what shows
        bpy.context.scene.frame_set(f)
        p = api.get_params(rig)
        np.testing.assert_allclose(api.evaluated_vertices(rig), tmodel.forward(p).vertices, atol=1e-5)


@pytest.mark.parametrize(
    ("content", "error", "needle"),
    [
        ("", BvhFormatError, "empty"),
        ("garbage\x00", BvhFormatError, "binary"),
        ("HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n", BvhFormatError, "truncated"),
        ("TRUNCATE", BvhFormatError, "truncated"),
        ("UNKNOWN", BvhMappingError, "Unknown joint names: Alpha, Beta"),
    ],
)
def test_bad_files_leave_the_scene_untouched(test_model_path, tmodel, tmp_path, content, error, needle):
    rig = api.create_human(bpy.context, model=test_model_path)
    if content in ("TRUNCATE", "UNKNOWN"):
        tposed_source(tmodel, tmp_path / "ok.bvh", frames=3)
        text = (tmp_path / "ok.bvh").read_text()
        if content == "TRUNCATE":
            content = text[: len(text) - 40]
        else:
            content = text.replace("Hips", "Alpha").replace("LowerBack", "Beta")
            for v in CMU_TEST_NAMES.values():
                content = content.replace(f" {v}\n", f" X{v}\n")
    path = tmp_path / "bad.bvh"
    path.write_text(content)
    before = _scene_state(rig)
    with pytest.raises(error) as ei:
        api.import_bvh(rig, path)
    assert needle in str(ei.value)
    if error is BvhMappingError:
        assert "Alpha" in ei.value.unknown and "XLeftArm" in ei.value.unknown
    assert _scene_state(rig) == before


def test_bad_map_and_missing_file(test_model_path, tmp_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    before = _scene_state(rig)
    with pytest.raises(JointMapError):
        api.import_bvh(rig, tmp_path / "x.bvh", mapping="no_such_map")
    with pytest.raises(BvhFormatError, match="no such file"):
        api.import_bvh(rig, tmp_path / "x.bvh")
    assert _scene_state(rig) == before


def test_operator_and_cancel_restore_the_character(test_model_path, tmodel, tmp_path):
    tposed_source(tmodel, tmp_path / "op.bvh", frames=6)
    rig = api.create_human(bpy.context, model=test_model_path)
    bpy.context.view_layer.objects.active = rig
    rig.pose.bones["elbow_l"].rotation_euler = (0.5, 0, 0)
    rig.pose.bones["elbow_l"].keyframe_insert("rotation_euler", frame=1)
    old_action = rig.animation_data.action
    before = _scene_state(rig)
    # Esc while importing, and Esc while baking: the character is back as it was
    for cancel_after in (2, 9):
        steps = anim_ops.ImportSteps(rig, str(tmp_path / "op.bvh"), anim_bvh.BvhImportOptions(), True)
        for _ in range(cancel_after):
            next(steps)
        steps.cancel()
        assert _scene_state(rig) == before
        assert rig.animation_data.action == old_action and not rig.atlas.correctives_baked
    # the operator (background: runs synchronously)
    assert bpy.ops.atlas.import_bvh(filepath=str(tmp_path / "op.bvh"), bake=False) == {"FINISHED"}
    assert rig.animation_data.action != old_action and rig.animation_data.action.name.endswith("|op")
    assert "atlas_placement" in rig.animation_data.action
    # importing again reuses the stored placement (no stacking of root motion); the modal runner's
    # execute() (scripts) does the same work
    loc1 = np.array(rig.location)
    assert bpy.ops.atlas.import_bvh_modal(filepath=str(tmp_path / "op.bvh"), bake=False) == {"FINISHED"}
    np.testing.assert_allclose(np.array(rig.location), loc1, atol=1e-6)
    assert character.is_rig(rig)
