"""Export for animation pipelines, proven by readers that are not Blender's exporters.

A shaped + expressed + posed static character with live correctives, and a 10-frame animation
with baked correctives (both on the default body), are exported once per module; every file is
re-read by usd-core UsdSkel, the Khronos glTF validator + a numpy skinning of the glTF accessors,
and ufbx (FBX clusters), and compared with ``Model.forward`` at every frame. The character must be
exactly as before each export (also after a failed or cancelled one)."""

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
import pytest
from atlas_bpy_helpers import assert_same_snapshot, character_snapshot
from test_panels import Recorder

from atlas_addon import api, character
from atlas_addon.core import Params
from atlas_addon.core import export_plan as ep
from atlas_addon.core.errors import AtlasModelError
from atlas_addon.export import exporter, verify, writers
from atlas_addon.operators import base as op_base

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-4  # m, the bound; measured ~2e-6
FORMATS = (("USD", "USD"), ("GLTF", "WEB"), ("FBX", "UNITY"), ("FBX", "UNREAL"))
VALIDATOR = verify.find_gltf_validator()
NO_VALIDATOR = "node or the npm gltf-validator is not installed (bash scripts/setup.sh installs it when npm exists)"


def _bind(model, p):
    rest = Params(shape=p.shape, skeleton=p.skeleton, skeletal_attributes=p.skeletal_attributes)
    return model.forward(rest, correctives=False).vertices


def _disambiguate(model):
    """What tells coincident model vertices apart in a glTF file (the test model has some)."""
    return {"skin": (model.joint_names, model.dense_skin_weights), "faces": model.faces}


def _read(fmt, path, frames, bind, animated, fps=24):
    if fmt == "USD":
        return verify.read_usd(path, frames)
    if fmt == "GLTF":
        return verify.read_gltf(path, bind, frames)
    return verify.read_fbx(path, frames, fps, animated)


def _shaped_params(model, rng):
    p = model.presets[model.preset_names[0]].resolved(model)
    p.skeletal_attributes = rng.normal(0, 0.12, model.num_attributes)  # per-joint scales and lengths too
    return p


@pytest.fixture(scope="module")
def static_export(tmp_path_factory, default_body_path):
    """Default body: preset identity + attribute offsets, three expressions, demo pose, global move."""
    bpy.ops.wm.read_homefile(use_empty=True)
    out = tmp_path_factory.mktemp("export_static")
    rig = api.create_human(bpy.context, model=default_body_path)
    model = api.model_of(rig)
    p = _shaped_params(model, np.random.default_rng(3))
    p.pose = api.pose_preset(rig, "DEMO")
    for name, v in (("jawOpen", 0.4), ("mouthSmileLeft", 0.6), ("eyeBlinkRight", 1.0)):
        p.expression[model.expression_names.index(name)] = v
    p.global_rotation = np.array([0.0, 0.0, 0.5])
    p.global_translation = np.array([0.4, -0.3, 0.05])
    api.set_params(rig, p)
    api.set_params(rig, api.get_params(rig))  # float32 as stored
    p = api.get_params(rig)
    assert api.correctives_enabled(rig)
    ref = model.forward(p).vertices
    np.testing.assert_allclose(api.evaluated_vertices(rig), ref, atol=1e-5)  # what the .blend shows
    before = character_snapshot(rig)
    results = {}
    for fmt, preset in FORMATS:
        results[(fmt, preset)] = api.export_character(rig, out, fmt, preset)
    after = character_snapshot(rig)
    # second opinion: Blender's FBX importer keeps the 77 bones and the rest orientations
    have = set(bpy.data.objects)
    bpy.ops.import_scene.fbx(filepath=results[("FBX", "UNITY")].path)
    arm = next(o for o in bpy.data.objects if o not in have and o.type == "ARMATURE")
    world = np.array(arm.matrix_world)
    reimport = {b.name: world @ np.array(b.matrix_local) for b in arm.data.bones}
    return dict(model=model, params=p, ref=ref, results=results, before=before, after=after, reimport=reimport)


@pytest.fixture(scope="module")
def anim_export(tmp_path_factory, default_body_path):
    """Default body: 10 keyed frames (pose, expressions, root motion), correctives baked."""
    bpy.ops.wm.read_homefile(use_empty=True)
    out = tmp_path_factory.mktemp("export_anim")
    rig = api.create_human(bpy.context, model=default_body_path)
    model = api.model_of(rig)
    rng = np.random.default_rng(7)
    base = _shaped_params(model, rng)
    api.set_params(rig, base)
    demo = api.pose_preset(rig, "DEMO")
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 10
    params = []
    for f in range(1, 11):
        p = base.copy()
        p.pose = demo * (f / 10) + rng.normal(0, 0.04, demo.shape)
        p.expression[:] = 0
        p.expression[model.expression_names.index("jawOpen")] = 0.08 * f
        p.global_translation = np.array([0.06 * f, 0.02 * f, 0.0])
        p.global_rotation = np.array([0.0, 0.0, 0.05 * f])
        api.set_params(rig, p)
        api.keyframe_params(rig, f)
    for f in range(1, 11):
        scene.frame_set(f)
        params.append(api.get_params(rig))
    scene.frame_set(4)
    res = api.bake_correctives(rig, 1, 10)
    assert res.keys >= 9 and rig.atlas.correctives_baked
    refs = [model.forward(p).vertices for p in params]
    scene.frame_set(6)
    np.testing.assert_allclose(api.evaluated_vertices(rig), refs[5], atol=1e-5)  # the baked character
    scene.frame_set(4)
    before = character_snapshot(rig)
    results = {}
    for fmt, preset in FORMATS[:3]:
        results[(fmt, preset)] = api.export_character(rig, out, fmt, preset, animation=True)
    after = character_snapshot(rig)
    return dict(
        model=model, params=params, refs=refs, results=results, before=before, after=after, fps=scene.render.fps
    )


# ------------------------------------------------------------------------------------- static
@pytest.mark.parametrize(("fmt", "preset"), FORMATS)
def test_static_export_read_back_equals_model(static_export, fmt, preset):
    d = static_export
    model, p, res = d["model"], d["params"], d["results"][(fmt, preset)]
    rb = _read(fmt, res.path, res.frames, _bind(model, p), animated=False)
    err = verify.max_error(rb, [d["ref"]])
    assert err <= TOL, f"{rb.reader}: {err * 1000:.3f} mm"
    assert sorted(rb.joint_names) == sorted(model.joint_names) and len(rb.joint_names) == 77
    assert set(model.expression_names) <= set(rb.morph_names)
    assert ep.CORRECTIVE_TARGET in rb.morph_names and res.correctives
    w = dict(zip(rb.morph_names, rb.morph_weights[0]))
    assert w["jawOpen"] == pytest.approx(0.4, abs=1e-6) and w["eyeBlinkRight"] == pytest.approx(1.0, abs=1e-6)
    assert w[ep.CORRECTIVE_TARGET] == pytest.approx(1.0)
    assert res.bytes < 4e6  # lean: sparse morph targets (the plain exporters wrote 18-22 MB)


def test_usd_binds_everything(static_export):
    d = static_export
    res = d["results"][("USD", "USD")]
    rb = verify.read_usd(res.path, res.frames)
    assert rb.info["skeletons"] == 1 and rb.info["animation_bound"]
    assert rb.info["meters_per_unit"] == 1.0 and rb.info["up_axis"] == "Z"
    assert max(rb.info["blend_shape_entries"]) < d["model"].num_vertices  # sparse blend shapes
    assert rb.info["default_time_pose"]  # a static file shows its pose at the default time too
    # the bound blend shapes carry the expression weights
    w = dict(zip(rb.morph_names, rb.morph_weights[0]))
    assert w["mouthSmileLeft"] == pytest.approx(0.6, abs=1e-6)


@pytest.mark.skipif(VALIDATOR is None, reason=NO_VALIDATOR)
def test_gltf_validator_clean(static_export):
    res = static_export["results"][("GLTF", "WEB")]
    report = verify.validate_gltf(res.path)["issues"]
    assert report["numErrors"] == 0 and report["numWarnings"] == 0, report["messages"][:5]


def test_gltf_layout(static_export):
    d = static_export
    res = d["results"][("GLTF", "WEB")]
    rb = verify.read_gltf(res.path, _bind(d["model"], d["params"]))
    assert rb.info["influence_sets"] == 2 and rb.info["max_influences"] == d["model"].skin_indices.shape[1]
    assert rb.info["sparse_targets"] == len(rb.morph_names) and rb.info["mesh_node_is_root"]
    assert rb.info["max_node_scale_deviation"] < 1e-5


@pytest.mark.parametrize("preset", ["UNITY", "UNREAL"])
def test_fbx_nodes_have_scale_one(static_export, preset):
    d = static_export
    res = d["results"][("FBX", preset)]
    rb = verify.read_fbx(res.path, res.frames, 24, False)
    assert rb.info["max_node_scale_deviation"] < 1e-5 and rb.info["unit_meters"] == 1.0
    assert rb.info["num_meshes"] == 1 and rb.info["num_bones"] == 77
    up = {"UNITY": 2, "UNREAL": 4}[preset]  # +Y / +Z up in the header
    assert rb.info["axes"][1] == up
    if preset == "UNREAL":  # Blender's own axes: no conversion rotation on any root node
        for q in rb.info["root_rotations"].values():
            assert abs(abs(q[3]) - 1.0) < 1e-6
    assert Path(res.path).name == f"ATLAS{ep.PRESETS[preset].suffix}.fbx"


def test_fbx_reimport_keeps_bones_and_rest_orientations(static_export):
    d = static_export
    plan = d["results"][("FBX", "UNITY")].plan
    re = d["reimport"]
    assert len(re) == 77 and set(re) == set(plan.skeleton.names)
    for j, name in enumerate(plan.skeleton.names):
        m = re[name]
        r = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
        rest = plan.skeleton.matrices[j]
        ang = np.linalg.norm(r - rest[:3, :3]) / np.sqrt(2)  # ≈ the angle between the frames (rad)
        assert ang < 1e-4, (name, ang)
        assert np.linalg.norm(m[:3, 3] - rest[:3, 3]) < 1e-4, name


def test_static_export_leaves_the_character_untouched(static_export):
    assert_same_snapshot(static_export["before"], static_export["after"])


def test_rest_is_the_shaped_identity(static_export):
    """The exported rest is FK of the identity at zero pose (the core), per-joint scales baked."""
    d = static_export
    plan = d["results"][("USD", "USD")].plan
    model, p = d["model"], d["params"]
    shaped = model.rest_joint_matrices_for(p)
    np.testing.assert_allclose(plan.skeleton.matrices[:, :3, 3], shaped[:, :3, 3], atol=1e-9)
    assert np.ptp(plan.skeleton.scales) > 0.01  # the identity has per-joint scales; the file has none


# ------------------------------------------------------------------------------------- animation
@pytest.mark.parametrize(("fmt", "preset"), FORMATS[:3])
def test_animation_read_back_equals_model_at_every_frame(anim_export, fmt, preset):
    d = anim_export
    model, res = d["model"], d["results"][(fmt, preset)]
    assert res.frames == list(range(1, 11))
    rb = _read(fmt, res.path, res.frames, _bind(model, d["params"][0]), animated=True, fps=d["fps"])
    assert len(rb.points) == 10
    err = verify.max_error(rb, d["refs"])
    assert err <= TOL, f"{rb.reader}: {err * 1000:.3f} mm"
    assert len(rb.joint_names) == 77 and set(model.expression_names) <= set(rb.morph_names)
    corr = [n for n in rb.morph_names if n.startswith(ep.CORRECTIVE_TARGET_PREFIX)]
    assert len(corr) >= 9  # one corrective target per distinct frame
    jaw = [dict(zip(rb.morph_names, w))["jawOpen"] for w in rb.morph_weights]
    np.testing.assert_allclose(jaw, 0.08 * np.arange(1, 11), atol=1e-5)  # keyed morph weights


@pytest.mark.skipif(VALIDATOR is None, reason=NO_VALIDATOR)
def test_animated_gltf_validator_clean(anim_export):
    report = verify.validate_gltf(anim_export["results"][("GLTF", "WEB")].path)["issues"]
    assert report["numErrors"] == 0 and report["numWarnings"] == 0, report["messages"][:5]


def test_animation_export_leaves_the_character_untouched(anim_export):
    assert_same_snapshot(anim_export["before"], anim_export["after"])


# ------------------------------------------------------------------------------------- bad input
@pytest.fixture
def small_rig(test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    p = api.get_params(rig)
    p.pose = api.pose_preset(rig, "DEMO")
    api.set_params(rig, p)
    return rig


def _no_temp_left(folder: Path) -> None:
    left = [p for p in folder.iterdir() if p.name.startswith(".") and ("atlas_" in p.name or "compact_" in p.name)]
    assert not left, left
    assert "ATLAS_export" not in bpy.data.scenes


def test_unwritable_path_is_a_clear_error(small_rig, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    before = character_snapshot(small_rig)
    with pytest.raises(ep.ExportError, match="cannot create the folder"):
        api.export_character(small_rig, blocker / "sub" / "x.fbx", "FBX")
    with pytest.raises(ep.ExportError, match="must end with"):
        api.export_character(small_rig, tmp_path / "x.obj", "FBX")
    with pytest.raises(ep.ExportError, match="is for FBX"):
        api.export_character(small_rig, tmp_path / "x.usdc", "USD", "UNITY")
    assert_same_snapshot(before, character_snapshot(small_rig), sink_tol=0)
    _no_temp_left(tmp_path)


def test_missing_model_file_is_a_clear_error(test_model_path, tmp_path):
    path = tmp_path / "gone.npz"
    path.write_bytes(Path(test_model_path).read_bytes())
    rig = api.create_human(bpy.context, model=str(path))
    path.unlink()
    before = character_snapshot(rig)
    with pytest.raises(AtlasModelError, match="could not be loaded"):
        api.export_character(rig, tmp_path / "x.glb", "GLTF")
    assert_same_snapshot(before, character_snapshot(rig), sink_tol=0)
    assert not (tmp_path / "x.glb").exists()
    _no_temp_left(tmp_path)


def test_live_correctives_off_exports_what_the_viewport_shows(small_rig, tmp_path):
    rig = small_rig
    model = api.model_of(rig)
    api.set_correctives_enabled(rig, False)
    p = api.get_params(rig)
    res = api.export_character(rig, tmp_path / "off.usdc", "USD")
    assert not res.correctives and any("live pose correctives are off" in w for w in res.warnings)
    rb = verify.read_usd(res.path, res.frames)
    assert verify.max_error(rb, [model.forward(p, correctives=False).vertices]) <= TOL
    np.testing.assert_allclose(api.evaluated_vertices(rig), model.forward(p, correctives=False).vertices, atol=1e-5)
    res = api.export_character(rig, tmp_path / "on.usdc", "USD", correctives="ON")
    assert res.correctives and not res.warnings
    rb = verify.read_usd(res.path, res.frames)
    assert verify.max_error(rb, [model.forward(p).vertices]) <= TOL
    assert not rig.atlas.correctives  # still off on the character


def test_failed_write_leaves_everything_as_before(small_rig, tmp_path, monkeypatch):
    """A failing exporter (after writing half a file) leaves the character and the folder as they were:
    a file that was there before is back, byte for byte."""
    before = character_snapshot(small_rig)
    previous = tmp_path / "x.fbx"
    previous.write_bytes(b"the user's previous export")

    def boom(context, copy, path, settings):
        path.write_bytes(b"half a file")
        raise ep.ExportError("simulated exporter failure")

    monkeypatch.setattr(writers, "write", boom)
    with pytest.raises(ep.ExportError, match="simulated"):
        api.export_character(small_rig, previous, "FBX", animation=True, frame_start=1, frame_end=3)
    assert_same_snapshot(before, character_snapshot(small_rig))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.fbx"]
    assert previous.read_bytes() == b"the user's previous export"
    monkeypatch.undo()
    res = api.export_character(small_rig, previous, "FBX")  # and a working export replaces it
    assert previous.read_bytes()[:18] == b"Kaydara FBX Binary" and res.files == [str(previous)]
    _no_temp_left(tmp_path)


def test_cancel_midway_cleans_up(small_rig, tmp_path):
    before = character_snapshot(small_rig)
    gen = exporter.iter_export(bpy.context, small_rig, tmp_path, "GLTF", animation=True, frame_start=1, frame_end=5)
    for _ in range(4):  # into the frame sampling
        next(gen)
    gen.close()  # Esc
    assert_same_snapshot(before, character_snapshot(small_rig))
    assert not list(tmp_path.iterdir())
    # and a full run of the same generator writes the file
    results = [r for _f, _m, r in exporter.iter_export(bpy.context, small_rig, tmp_path, "GLTF") if r is not None]
    assert len(results) == 1 and Path(results[0].path).name == "ATLAS.glb"
    _no_temp_left(tmp_path)


def test_constraints_and_non_root_bone_moves(small_rig, tmp_path):
    """The export reads the evaluated pose: a constraint counts; a moved non-root bone is reported."""
    rig = small_rig
    model = api.model_of(rig)
    arm = "elbow_l"
    c = rig.pose.bones[arm].constraints.new("LIMIT_ROTATION")
    c.use_limit_x, c.min_x, c.max_x, c.owner_space = True, 0.9, 0.9, "LOCAL"
    bpy.context.view_layer.update()
    res = api.export_character(rig, tmp_path / "c.usdc", "USD")
    p = res.plan.frame_params[0]
    assert p.pose[model.joint_names.index(arm), 0] == pytest.approx(0.9, abs=1e-5)
    rb = verify.read_usd(res.path, res.frames)
    np.testing.assert_allclose(rb.points[0], api.evaluated_vertices(rig), atol=TOL)
    lim = rig.pose.bones[arm].constraints.new("LIMIT_LOCATION")  # (location channels are driven)
    lim.use_min_x = lim.use_max_x = True
    lim.min_x = lim.max_x = 0.03
    lim.owner_space = "LOCAL"
    bpy.context.view_layer.update()
    res = api.export_character(rig, tmp_path / "m.usdc", "USD")
    assert any("bone locations other than the root" in w for w in res.warnings)


# ------------------------------------------------------------------------------------- UI
def test_operator_menu_and_panel(small_rig, tmp_path):
    from atlas_addon.ui import menus
    from atlas_addon.ui.panels import ATLAS_PT_export

    assert menus.menu_export in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()
    menu = Recorder()
    menus.menu_export(SimpleNamespace(layout=menu), bpy.context)
    assert "atlas.export_character" in [o.idname for o in menu.operators()]
    path = tmp_path / "op.glb"
    assert bpy.ops.atlas.export_character(filepath=str(path), format="GLTF", preset="WEB") == {"FINISHED"}
    assert path.is_file() and bpy.context.scene.atlas.export.last_path == str(path)
    s = bpy.context.scene.atlas.export
    s.format, s.animation, s.frame_step = "USD", True, 2
    s.use_scene_range, s.frame_start, s.frame_end = False, 1, 5
    usd = tmp_path / "panel.usdc"
    assert bpy.ops.atlas.export_character("EXEC_DEFAULT", filepath=str(usd), use_scene_settings=True) == {"FINISHED"}
    assert usd.is_file()
    from pxr import Usd

    stage = Usd.Stage.Open(str(usd))
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, 5.0)
    # typed errors are reported, not raised into Blender (bpy.ops turns the report into RuntimeError)
    op_base.RERAISE = False
    with pytest.raises(RuntimeError, match="must end with"):
        bpy.ops.atlas.export_character(filepath=str(tmp_path / "x.obj"), format="FBX")
    # the panel: format/preset/options and the export buttons (Export Again when the last file fits)
    lay = Recorder()
    ATLAS_PT_export.draw(SimpleNamespace(layout=lay), SimpleNamespace(active_object=small_rig, scene=bpy.context.scene))
    props = {e.args[1] for e in lay.calls("prop")}
    assert {"format", "preset", "animation", "correctives", "expressions", "exact", "usd_points"} <= props
    ops = lay.operators()
    assert [o.idname for o in ops] == ["atlas.export_character", "atlas.export_character"]
    assert ops[1].filepath == str(usd) and ops[1].use_scene_settings


# ------------------------------------------------------------------------------------- headless
def _run(script, args, cwd):
    return subprocess.run(
        [sys.executable, str(ROOT / script), *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def test_headless_export_from_blend_and_params(test_model_path, tmp_path):
    rig = api.create_human(bpy.context, model=test_model_path, name="Hero")
    p = api.get_params(rig)
    p.pose = api.pose_preset(rig, "T_POSE")
    api.set_params(rig, p)
    p = api.get_params(rig)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    out = tmp_path / "out"
    proc = _run("headless/export.py", ["--blend", str(blend), "--format", "usd,glb", "--out", str(out)], tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[atlas] wrote" in proc.stdout and "export 100%" in proc.stdout
    summary = json.loads((out / "export_summary.json").read_text())
    assert [e["format"] for e in summary["exports"]] == ["USD", "GLTF"]
    model = api.model_of(rig)
    rb = verify.read_usd(out / "Hero.usdc", [1])
    assert verify.max_error(rb, [model.forward(p).vertices]) <= TOL
    # an animation from a parameter file
    frames = []
    for f in (1, 2, 3):
        q = p.copy()
        q.pose = p.pose * f / 3
        frames.append({"frame": f, "params": q.to_dict()})
    pj = tmp_path / "anim.json"
    pj.write_text(json.dumps({"fps": 30, "frames": frames}))
    proc = _run(
        "headless/export.py",
        ["--params", str(pj), "--model", test_model_path, "--format", "glb", "--out", str(out), "--name", "Anim"],
        tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rb = verify.read_gltf(out / "Anim.glb", _bind(model, p), [1, 2, 3], **_disambiguate(model))
    refs = [model.forward(Params.from_dict(fr["params"])).vertices for fr in frames]
    assert len(rb.points) == 3 and verify.max_error(rb, refs) <= TOL
    np.testing.assert_allclose(rb.info["times"], [0.0, 1 / 30, 2 / 30], atol=1e-4)


def test_headless_export_errors(tmp_path):
    proc = _run("headless/export.py", ["--blend", str(tmp_path / "none.blend"), "--out", str(tmp_path)], tmp_path)
    assert proc.returncode == 2 and "cannot open" in proc.stdout
    proc = _run("headless/export.py", ["--blend", "x.blend", "--format", "obj"], tmp_path)
    assert proc.returncode != 0 and "unknown export format" in proc.stderr


def test_export_keeps_working_when_rig_rest_differs(small_rig, tmp_path):
    """The exported rest comes from the core (FK of the identity), not from how the rig stores its
    identity: the file is the same whatever the rig's rest skeleton is (issue 13 may store the
    shaped skeleton as the armature rest)."""
    res = api.export_character(small_rig, tmp_path / "a.usdc", "USD")
    model = api.model_of(small_rig)
    p = api.get_params(small_rig)
    np.testing.assert_allclose(
        res.plan.skeleton.matrices[:, :3, 3], model.rest_joint_matrices_for(p)[:, :3, 3], atol=1e-9
    )
    assert character.rig_of(small_rig) is small_rig and os.path.isfile(res.path)


def test_options_points_cache_shape_targets_and_folded_expressions(small_rig, tmp_path):
    rig = small_rig
    model = api.model_of(rig)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 3
    base = api.get_params(rig)
    for f in (1, 2, 3):
        q = base.copy()
        q.pose = base.pose * f / 3
        q.expression[0] = 0.3 * f
        api.set_params(rig, q)
        api.keyframe_params(rig, f)
    params = []
    for f in (1, 2, 3):
        scene.frame_set(f)
        params.append(api.get_params(rig))
    refs = [model.forward(q).vertices for q in params]
    res = api.export_character(rig, tmp_path / "cache.usdc", "USD", animation=True, usd_points=True)
    rb = verify.read_usd(res.path, res.frames)
    assert rb.info["skeletons"] == 0 and not rb.morph_names  # a geometry cache: points per frame
    assert verify.max_error(rb, refs) <= TOL
    res = api.export_character(rig, tmp_path / "shapes.glb", "GLTF", animation=True, shape_targets=True)
    rb = verify.read_gltf(res.path, _bind(model, params[0]), res.frames, **_disambiguate(model))
    assert res.targets["shape"] == model.num_shape and verify.max_error(rb, refs) <= TOL
    assert all(n in rb.morph_names for n in rp_shape_names(model)), rb.morph_names
    res = api.export_character(rig, tmp_path / "noexpr.fbx", "FBX", animation=True, expressions=False)
    rb = verify.read_fbx(res.path, res.frames, scene.render.fps, True)
    assert not set(model.expression_names) & set(rb.morph_names) and verify.max_error(rb, refs) <= TOL


def rp_shape_names(model):
    from atlas_addon.core import rigplan as rp

    return rp.param_layout(model).shape_names


def test_levels_of_detail(default_body_path, tmp_path):
    """A character showing a level of detail exports that mesh (the barycentric map of the full
    model, exact: the map is linear); ``lod=`` picks another one, or the full mesh."""
    rig = api.create_human(bpy.context, model=default_body_path)
    model = api.model_of(rig)
    name = "decimated_10" if "decimated_10" in model.lod_names else model.lod_names[-1]
    api.set_lod(rig, name)
    p = api.get_params(rig)
    p.pose = api.pose_preset(rig, "DEMO")
    p.expression[model.expression_names.index("jawOpen")] = 0.5
    api.set_params(rig, p)
    p = api.get_params(rig)
    res = api.export_character(rig, tmp_path / "lod.usdc", "USD")
    plan = res.plan
    assert plan.lod == name and plan.num_vertices == model.lod(name)[1].shape[0]
    want = plan.to_mesh(model.forward(p).vertices)
    rb = verify.read_usd(res.path, res.frames)
    assert rb.points[0].shape == want.shape and verify.max_error(rb, [want]) <= TOL
    assert set(model.expression_names) <= set(rb.morph_names)
    res = api.export_character(rig, tmp_path / "lod.glb", "GLTF")
    bind = res.plan.to_mesh(_bind(model, p))
    rb = verify.read_gltf(res.path, bind, res.frames)
    assert verify.max_error(rb, [want]) <= TOL and rb.info["max_influences"] <= 8
    full = api.export_character(rig, tmp_path / "full.usdc", "USD", lod="full")
    assert full.plan.num_vertices == model.num_vertices
    with pytest.raises(ep.ExportError, match="no level of detail"):
        api.export_character(rig, tmp_path / "x.usdc", "USD", lod="nope")
