"""Files saved before issue 13 (rig version 1) open, are migrated on load and work exactly.

``fixtures/rig_v1/`` was written by the version-1 add-on (``make_fixture.py``): characters of the
synthetic model with identity, expressions, pose, live correctives, an animation (bones and a
surface slider keyed), a user driver on the rig, an Alt+D copy saved while it still shared the
mesh, and the vertices the old add-on evaluated."""

import shutil
from pathlib import Path

import bpy
import numpy as np
import pytest

from atlas_addon import api, character
from atlas_addon.core import identity as ident
from atlas_addon.drivers import native as drivers_native
from atlas_addon.drivers import stage

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "rig_v1"
TOL = 1e-5


@pytest.fixture
def legacy_file(tmp_path):
    for name in ("rig_v1.blend", "atlas_test_model.npz"):
        shutil.copy(FIXTURE / name, tmp_path / name)
    return tmp_path / "rig_v1.blend"


def _expected():
    return dict(np.load(FIXTURE / "rig_v1_expected.npz"))


def _parity(rig) -> float:
    bpy.context.view_layer.update()
    model = character.model_for(rig)
    out = model.forward(api.get_params(rig), correctives=True)
    return float(np.abs(api.evaluated_vertices(rig) - out.vertices).max())


def test_version1_file_is_migrated_on_load_and_stays_exact(legacy_file):
    bpy.ops.wm.open_mainfile(filepath=str(legacy_file))
    expected = _expected()
    posed, anim = bpy.data.objects["Posed"], bpy.data.objects["Animated"]
    for rig in (posed, anim):
        assert rig.atlas.rig_version == ident.RIG_VERSION
        body = character.body_of(rig)
        key = body.data.shape_keys
        # no version-1 drivers or properties left; the mirror and the stage are there
        assert not [
            fc for fc in (rig.animation_data.drivers if rig.animation_data else []) if "pose.bones" in fc.data_path
        ]
        assert not [p for p in key.keys() if p.startswith(ident.LEGACY_KEY_PROPERTIES)]  # noqa: SIM118
        assert all(p in key for p in ident.MIRROR_PROPERTIES.values())
        assert stage.stage_problem(rig, body) is None and body.show_only_shape_key
        assert [m.name for m in body.modifiers] == [stage.MODIFIER, "ATLAS Pose Correctives", "ATLAS_armature"]
        fcs = list(drivers_native.iter_character_drivers(rig, key))
        assert fcs and all(fc.driver.is_simple_expression or fc.data_path == '["user_value"]' for fc in fcs)
    # the version-1 linked duplicate got its own mesh, is exact and independent
    linked = bpy.data.objects["Linked"]
    assert linked.atlas.rig_version == ident.RIG_VERSION
    lbody = character.body_of(linked)
    assert lbody.data != character.body_of(posed).data and stage.stage_problem(linked, lbody) is None
    np.testing.assert_allclose(api.evaluated_vertices(linked), expected["Linked_1"], atol=TOL)
    # the user's driver and the user's object are kept
    assert posed.animation_data.drivers.find('["user_value"]') is not None
    assert bpy.data.objects["Posed_prop"].parent == posed
    # the same bodies as the old add-on evaluated, and Model.forward
    scene = bpy.context.scene
    for frame in (1, 4, 11):
        scene.frame_set(frame)
        for rig in (posed, anim):
            got = api.evaluated_vertices(rig)
            np.testing.assert_allclose(got, expected[f"{rig.name}_{frame}"], atol=TOL)
            assert _parity(rig) <= TOL, (rig.name, frame)
    # the animated slider is applied from its f-curve (frame 4 lies between the keys)
    scene.frame_set(4)
    mirror = np.array(character.body_of(anim).data.shape_keys[ident.MIRROR_PROPERTIES["shape"]])
    assert mirror[0] == pytest.approx(anim.atlas.shape[0].value, abs=1e-6)
    # sliders and poses work, the bones are locked where they carry the skeleton
    before = api.evaluated_vertices(posed)
    linked.atlas.shape[0].value = 3.0  # the former linked copy moves alone
    assert _parity(linked) <= TOL
    np.testing.assert_array_equal(api.evaluated_vertices(posed), before)
    posed.atlas.skeleton[0].value = -1.2
    posed.atlas.shape[1].value = 2.0
    posed.pose.bones[3].rotation_euler.x += 0.4
    assert _parity(posed) <= TOL
    plan = ident.bone_channels(character.model_for(posed))
    order = character.bone_order(posed, character.model_for(posed))
    locks = np.array([pb.lock_location for pb in posed.pose.bones])
    assert np.all(locks[plan.location_mask[order]])


def test_a_migrated_file_saves_and_reopens_without_migrating_again(legacy_file, tmp_path, caplog):
    bpy.ops.wm.open_mainfile(filepath=str(legacy_file))
    out = tmp_path / "migrated.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(out))
    caplog.set_level("INFO", logger="atlas")
    bpy.ops.wm.open_mainfile(filepath=str(out))
    assert not [r for r in caplog.records if "migrated" in r.getMessage()]
    for name in ("Posed", "Animated", "Linked"):
        rig = bpy.data.objects[name]
        assert rig.atlas.rig_version == ident.RIG_VERSION
        assert _parity(rig) <= TOL


def test_without_its_model_a_version1_character_keeps_working_the_old_way(tmp_path, caplog):
    shutil.copy(FIXTURE / "rig_v1.blend", tmp_path / "rig_v1.blend")  # no model file next to it
    caplog.set_level("WARNING", logger="atlas")
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "rig_v1.blend"))
    posed = bpy.data.objects["Posed"]
    assert posed.atlas.rig_version == 1
    assert any("could not be migrated" in r.getMessage() for r in caplog.records)
    bpy.context.view_layer.update()
    got = np.array(
        [v.co for v in character.body_of(posed).evaluated_get(bpy.context.evaluated_depsgraph_get()).data.vertices]
    )
    world = np.array(posed.matrix_world)
    got = got @ world[:3, :3].T + world[:3, 3]
    np.testing.assert_allclose(got, _expected()["Posed_1"], atol=TOL)  # its old drivers still evaluate
