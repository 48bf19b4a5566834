"""Helpers shared by the Blender tests (a uniquely named module: ``conftest`` is not importable
reliably when several test folders have one)."""

import numpy as np

from atlas_addon.core import Params


def random_params(model, rng, pose_scale=0.4) -> Params:
    """Random parameters covering every field (within the property ranges)."""
    return Params(
        shape=rng.normal(0, 1.5, model.num_shape),
        expression=rng.uniform(-0.2, 1.2, model.num_expression),
        skeleton=rng.normal(0, 1.2, model.num_skeleton),
        skeletal_attributes=rng.normal(0, 0.12, model.num_attributes),
        pose=rng.normal(0, pose_scale, (model.num_joints, 3)),
        global_rotation=rng.normal(0, 0.6, 3),
        global_translation=rng.normal(0, 1.0, 3),
    )


def read_vertex_weights(obj) -> np.ndarray:
    """Dense (V, G) float32 deform weights (per-vertex loop: Blender has no bulk access to vertex
    group weights; test-only, never in the add-on)."""
    me = obj.data
    out = np.zeros((len(me.vertices), len(obj.vertex_groups)), dtype=np.float32)
    for v in me.vertices:
        for g in v.groups:
            out[v.index, g.group] = g.weight
    return out


def _floats(coll, prop, width):
    out = np.empty(len(coll) * width, dtype=np.float32)
    if len(coll):
        coll.foreach_get(prop, out)
    return out


def _fcurves(ad):
    from atlas_addon.bridge import anim_io

    fcs = anim_io.fcurves(ad) or ()
    out = {}
    for fc in fcs:
        co = np.empty(len(fc.keyframe_points) * 2, dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        out[(fc.data_path, fc.array_index)] = co.tolist()
    drivers = [(d.data_path, d.array_index, d.driver.expression) for d in ad.drivers] if ad is not None else []
    return {"action": ad.action.name if ad is not None and ad.action else None, "keys": out, "drivers": drivers}


def _rna_values(struct):
    """Plain (non-pointer, non-collection) RNA property values of a struct."""
    out = {}
    for p in struct.bl_rna.properties:
        if p.identifier in ("rna_type",) or p.type in ("POINTER", "COLLECTION"):
            continue
        v = getattr(struct, p.identifier)
        out[p.identifier] = tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v
    return out


def character_snapshot(rig) -> dict:
    """Everything of a character an export must leave alone: names, transforms, visibility,
    selection, every parameter, bones, pose channels, shape keys (values and coordinates),
    modifiers, drivers and keyframes, the scene frame, and the number of datablocks of every kind.
    The live-corrective sink's float data are kept apart (``sink``) for a tolerance comparison."""
    import bpy

    from atlas_addon import character

    bpy.context.evaluated_depsgraph_get()  # up to date (the live correctives are written on evaluation)
    body = character.body_of(rig)
    scene = bpy.context.scene
    a = rig.atlas
    snap = {
        "counts": {
            k: len(getattr(bpy.data, k))
            for k in dir(bpy.data)
            if isinstance(getattr(bpy.data, k, None), bpy.types.bpy_prop_collection)
        },
        "names": (rig.name, rig.data.name, body.name, body.data.name),
        "objects": {
            o.name: (
                np.array(o.matrix_world).round(9).tolist(),
                o.hide_render,
                o.hide_viewport,
                o.hide_get(),
                o.select_get(),
                o.parent.name if o.parent else None,
            )
            for o in scene.objects
        },
        "active": bpy.context.view_layer.objects.active.name if bpy.context.view_layer.objects.active else None,
        "scene": (scene.frame_current, scene.frame_subframe, scene.frame_start, scene.frame_end, scene.render.fps),
        "atlas": _rna_values(a),
        "params": {k: [(it.name, it.value) for it in getattr(a, k)] for k in ("shape", "expression", "skeleton")}
        | {"attributes": [(it.name, it.value, it.group, it.kind) for it in a.attributes]},
        "bones": [
            (b.name, b.parent.name if b.parent else None, np.array(b.matrix_local).tolist()) for b in rig.data.bones
        ],
        "pose": {
            pb.name: (
                pb.rotation_mode,
                tuple(pb.rotation_euler),
                tuple(pb.rotation_quaternion),
                tuple(pb.location),
                tuple(pb.scale),
                len(pb.constraints),
            )
            for pb in rig.pose.bones
        },
        "rig_anim": _fcurves(rig.animation_data),
        "vertices": _floats(body.data.vertices, "co", 3).tolist(),
        "modifiers": [(m.name, m.type, m.show_viewport, m.show_render) for m in body.modifiers],
        "materials": [m.name if m else None for m in body.data.materials],
        "vertex_groups": [g.name for g in body.vertex_groups],
    }
    key = body.data.shape_keys
    if key is not None:
        snap["keys"] = [
            (kb.name, kb.value, kb.mute, kb.slider_min, kb.slider_max, kb.relative_key.name) for kb in key.key_blocks
        ]
        snap["key_coords"] = {
            kb.name: _floats(kb.points if hasattr(kb, "points") else kb.data, "co", 3) for kb in key.key_blocks
        }
        snap["key_anim"] = _fcurves(key.animation_data)
    helper = a.corrective_helper
    snap["sink"] = None
    if helper is not None and "atlas_corrective" in helper.data.attributes:
        snap["sink"] = _floats(helper.data.attributes["atlas_corrective"].data, "vector", 3)
    return snap


def assert_same_snapshot(before: dict, after: dict, sink_tol: float = 1e-6) -> None:
    """Equal snapshots; the corrective offsets (live key / sink) within ``sink_tol`` (the live
    evaluator re-derives them after the scene frame is restored)."""
    from atlas_addon.core import naming

    b, a = dict(before), dict(after)
    bk, ak = b.pop("key_coords", {}), a.pop("key_coords", {})
    bs, as_ = b.pop("sink"), a.pop("sink")
    for k in b:
        assert b[k] == a[k], f"snapshot differs in {k!r}"
    assert set(bk) == set(ak)
    for name in bk:
        tol = sink_tol if name == naming.CORRECTIVE_KEY else 0.0
        np.testing.assert_allclose(ak[name], bk[name], atol=tol, rtol=0, err_msg=name)
    if bs is not None:
        np.testing.assert_allclose(as_, bs, atol=sink_tol, rtol=0)
