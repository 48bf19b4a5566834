"""Register/unregister cleanliness; works after read_factory_settings and after save + reopen."""

from pathlib import Path

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import random_params

import atlas_addon
from atlas_addon import api, character, registration
from atlas_addon.core import Params
from atlas_addon.core.identity import RIG_VERSION
from atlas_addon.drivers import native as drivers_native


def _state():
    return {
        "classes": sorted(
            c.__name__
            for c in registration.CLASSES
            if hasattr(bpy.types, c.__name__) or getattr(c, "is_registered", False)
        ),
        "object_prop": hasattr(bpy.types.Object, "atlas"),
        "scene_prop": hasattr(bpy.types.Scene, "atlas"),
        "ops": sorted(n for n in dir(bpy.ops.atlas) if not n.startswith("_")),
        "handlers": [fn.__name__ for lst, fn in registration.HANDLERS if fn in lst],
        "handler_counts": {
            name: len(getattr(bpy.app.handlers, name))
            for name in (
                "load_pre",
                "load_post",
                "undo_post",
                "redo_post",
                "depsgraph_update_pre",
                "depsgraph_update_post",
                "frame_change_pre",
                "frame_change_post",
            )
        },
    }


def test_register_unregister_register_leaves_no_leftovers():
    registered = _state()
    assert registered["object_prop"] and registered["scene_prop"]
    assert "add_human" in registered["ops"] and registered["handlers"]
    assert all(getattr(c, "is_registered", False) for c in registration.CLASSES)
    try:
        atlas_addon.unregister()
        gone = _state()
        assert not gone["object_prop"] and not gone["scene_prop"]
        assert not any(getattr(c, "is_registered", False) for c in registration.CLASSES)
        assert gone["handlers"] == []
        removed = sum(registered["handler_counts"].values()) - sum(gone["handler_counts"].values())
        assert removed == len(registration.HANDLERS)
        assert not hasattr(bpy.types, "ATLAS_PT_main")
        atlas_addon.unregister()  # a second unregister is a no-op
    finally:
        atlas_addon.register()
    again = _state()
    assert again == registered
    atlas_addon.register()  # a second register is a no-op
    assert _state() == registered


def test_works_after_factory_settings(test_model_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert hasattr(bpy.types.Object, "atlas") and registration.on_reset in bpy.app.handlers.load_post
    rig = api.create_human(bpy.context, model=test_model_path)
    model = api.model_of(rig)
    api.set_params(rig, Params(skeleton=[1.0], shape=[1.0]))
    np.testing.assert_allclose(
        api.evaluated_vertices(rig), model.forward(api.get_params(rig), correctives=True).vertices, atol=1e-5
    )


def test_save_and_reopen(model_path, model, rng, tmp_path):
    rig = api.create_human(bpy.context, model=model_path, name="Saved")
    p = random_params(model, rng)
    api.set_params(rig, p)
    stored = api.get_params(rig)
    path = str(tmp_path / "character.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    assert "Saved" not in bpy.data.objects
    bpy.ops.wm.open_mainfile(filepath=path)
    rig = bpy.data.objects["Saved"]
    assert rig.atlas.role == "RIG" and rig.atlas.body is not None
    again = api.get_params(rig)
    assert again.allclose(stored, atol=0.0)
    out = model.forward(again, correctives=True)
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=1e-5)
    # drivers still evaluate after the reload: change a parameter through the UI path
    rig.atlas.skeleton[0].value = -1.5
    rig.atlas.shape[0].value = 2.5
    out = model.forward(api.get_params(rig), correctives=True)
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=1e-5)
    np.testing.assert_allclose(api.evaluated_joint_matrices(rig), out.joint_matrices, atol=1e-5)
    key = character.body_of(rig).data.shape_keys
    fcs = list(drivers_native.iter_character_drivers(rig, key))
    assert fcs and all(fc.driver.is_simple_expression and fc.driver.is_valid for fc in fcs)
    assert rig.atlas.rig_version == RIG_VERSION and rig.atlas.identity_stage is not None


def test_load_post_handler_is_persistent_and_cheap(test_model_path, tmp_path):
    path = str(tmp_path / "empty.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    for name in ("load_pre", "load_post", "undo_post", "redo_post"):
        assert registration.on_reset in getattr(bpy.app.handlers, name)
    registration.on_reset(None)  # callable directly, never raises


@pytest.mark.parametrize("mode", ["use_empty", "startup"])
def test_homefile_variants(test_model_path, mode):
    bpy.ops.wm.read_homefile(use_empty=(mode == "use_empty"))
    rig = api.create_human(bpy.context, model=test_model_path)
    assert api.evaluated_vertices(rig).shape == (api.model_of(rig).num_vertices, 3)


def test_one_cache_policy(test_model_path):
    """Every runtime cache is in the registry; the reset handler drops the BLEND ones (load, undo,
    redo), unregister drops all of them."""
    from atlas_addon.core import caches

    rig = api.create_human(bpy.context, model=test_model_path)
    api.get_params(rig)  # fills the bone-order cache
    bpy.context.view_layer.update()  # fills the evaluator's caches
    by_name = {c.name: c for c in caches.registered()}
    for name in ("bone_orders", "live_correctives", "scene_rigs", "preset_enum_items", "applied_identity"):
        assert by_name[name].lifetime == caches.Lifetime.BLEND, name
    for name in ("models", "measurers", "rig_fingerprints", "bone_channels"):
        assert by_name[name].lifetime == caches.Lifetime.MODEL, name
    assert by_name["bone_orders"] and by_name["live_correctives"] and by_name["models"]
    doc = (Path(__file__).resolve().parents[2] / "docs" / "architecture.md").read_text()
    for name in by_name:  # the policy is documented cache by cache
        assert f"| `{name}`" in doc, f"docs/architecture.md does not list the cache {name!r}"
    registration.on_reset()
    assert not any(c for c in caches.registered() if c.lifetime == caches.Lifetime.BLEND)
    assert by_name["models"]
    try:
        atlas_addon.unregister()
        assert not any(len(c) for c in caches.registered())
    finally:
        atlas_addon.register()
