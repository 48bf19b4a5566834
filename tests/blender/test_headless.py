"""headless/make_human.py: .blend + preview PNG + JSON summary, re-read by independent readers."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "headless" / "make_human.py"


def _run(args, cwd, env=None):
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], cwd=cwd, capture_output=True, text=True, timeout=300, env=env
    )


@pytest.fixture(scope="module")
def headless_run(tmp_path_factory, test_model_path):
    out = tmp_path_factory.mktemp("headless")
    (out / "tmp").mkdir()
    env = dict(os.environ, TMPDIR=str(out / "tmp"))  # Blender's session temp directory goes here
    proc = _run(
        [
            "--model",
            test_model_path,
            "--random",
            "3",
            "--pose",
            "demo",
            "--out",
            str(out),
            "--resolution",
            "160",
            "--export",
            "fbx,glb",
            "--expression",
            "jawOpen=0.5",
        ],
        cwd=out,
        env=env,
    )
    return proc, out


def test_outputs(headless_run, test_model_path):
    """The job in a subprocess: rc 0 (bpy 4.2 used to give -11 here, 4.5 to hang), every output."""
    proc, out = headless_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # the job's exit (atlas_addon.bpy_exit) flushed its last line and removed Blender's temp directory
    atlas_lines = [line for line in proc.stdout.splitlines() if line.startswith("[atlas] ")]
    assert atlas_lines[-1].startswith("[atlas] wrote json: ")
    assert not list((out / "tmp").glob("blender_*"))
    assert "[atlas] creating the character" in proc.stdout and "[atlas] wrote json" in proc.stdout
    summary = json.loads((out / "ATLAS_seed3.json").read_text())
    assert summary["identity"] == {"preset": None, "seed": 3} and summary["pose"] == "demo"
    assert summary["model"]["vertices"] > 0 and summary["rig"]["drivers"] > 0
    assert {"height", "arm_span", "leg_length", "shoulder_width", "waist", "hip"} <= set(summary["measurements_cm"])
    assert summary["height_m"] == pytest.approx(summary["measurements_cm"]["height"] / 100, abs=1e-3)
    for key in ("import", "register", "create_human", "render", "save_blend", "total"):
        assert key in summary["timings_s"]
    for key in ("blend", "png", "json", "fbx", "glb"):
        assert Path(summary["files"][key]).is_file(), key
    # the PNG, read by OpenImageIO
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(summary["files"]["png"])
    spec = buf.spec()
    assert (spec.width, spec.height) == (120, 160)
    px = buf.get_pixels(oiio.FLOAT)
    assert px.std() > 0.02  # not a blank image
    # the glTF binary, read by trimesh: one skinned mesh with the model's vertex count (± UV seams)
    import trimesh

    scene = trimesh.load(summary["files"]["glb"])
    meshes = list(scene.geometry.values()) if hasattr(scene, "geometry") else [scene]
    assert meshes and sum(len(m.vertices) for m in meshes) >= summary["model"]["vertices"]
    # the parameters in the JSON are the character's
    from atlas_addon.core import Params, load_model

    model = load_model(test_model_path)
    p = Params.from_dict(summary["params"])
    np.testing.assert_allclose(p.skeleton, model.sample_params(3).skeleton, atol=1e-6)
    assert p.pose.any()
    assert p.expression[model.expression_names.index("jawOpen")] == pytest.approx(0.5)


def test_blend_reopens_with_working_drivers(headless_run, test_model_path):
    import bpy

    from atlas_addon import api
    from atlas_addon.core import Params

    _, out = headless_run
    summary = json.loads((out / "ATLAS_seed3.json").read_text())
    bpy.ops.wm.open_mainfile(filepath=summary["files"]["blend"])
    rig = bpy.data.objects["ATLAS"]
    p = api.get_params(rig)
    assert p.allclose(Params.from_dict(summary["params"]), atol=1e-6)
    model = api.model_of(rig)
    np.testing.assert_allclose(api.evaluated_vertices(rig), model.forward(p, correctives=True).vertices, atol=1e-5)


def test_errors_exit_nonzero(tmp_path, test_model_path):
    proc = _run(["--model", test_model_path, "--preset", "nope", "--out", str(tmp_path), "--no-render"], cwd=tmp_path)
    assert proc.returncode == 2 and "no preset 'nope'" in proc.stdout
    proc = _run(
        ["--model", test_model_path, "--expression", "frown=1", "--out", str(tmp_path), "--no-render"], cwd=tmp_path
    )
    assert proc.returncode == 2 and "no expression 'frown'" in proc.stdout
    proc = _run(["--export", "obj"], cwd=tmp_path)
    assert proc.returncode != 0 and "unknown export format" in proc.stderr
    proc = _run(
        ["--model", test_model_path, "--measure", "height=170,wingspan=3", "--out", str(tmp_path), "--no-render"],
        cwd=tmp_path,
    )
    assert proc.returncode == 2 and "unknown measurement 'wingspan'" in proc.stdout
    proc = _run(["--model", test_model_path, "--hand", "fist", "--out", str(tmp_path), "--no-render"], cwd=tmp_path)
    assert proc.returncode == 2 and "no recognisable" in proc.stdout  # the test model has no fingers


def test_blender_style_argv(monkeypatch):
    sys.path.insert(0, str(ROOT))
    from headless import make_human

    monkeypatch.setattr(
        sys,
        "argv",
        ["blender", "--background", "--python", str(SCRIPT), "--", "--random", "5", "--pose", "t", "--no-render"],
    )
    args = make_human.parse_args()
    assert args.random == 5 and args.pose == "t" and args.no_render


def test_headless_on_each_model_with_usd(model_path, model, tmp_path):
    """Every model (the default body included): no render, USD export read back by pxr."""
    proc = _run(
        [
            "--model",
            model_path,
            "--preset",
            model.preset_names[0],
            "--pose",
            "t",
            "--no-render",
            "--export",
            "usd",
            "--out",
            str(tmp_path),
        ],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((tmp_path / "ATLAS.json").read_text())
    assert summary["model"]["joints"] == model.num_joints and summary["pose"] == "t"
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(summary["files"]["usd"])
    skel = next(UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton))
    joints = [str(j).split("/")[-1] for j in skel.GetJointsAttr().Get()]
    assert sorted(joints) == sorted(model.joint_names)


def test_main_job_exports_pass_the_independent_readers(tmp_path):
    """The exact command of the README (scripts/main.sh; preview render on, which hides the rig
    just before the exports) writes FBX/glTF/USD that the readers see as the character."""
    from atlas_addon.core import Params, load_model
    from atlas_addon.core import export_plan as ep
    from atlas_addon.export import verify

    out = tmp_path / "main"
    proc = subprocess.run(
        ["bash", str(ROOT / "scripts" / "main.sh"), "--out", str(out), "--resolution", "128"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    summary = json.loads((out / "ATLAS.json").read_text())
    files = summary["files"]
    assert {Path(files[k]).name for k in ("fbx", "glb", "usd")} == {"ATLAS.fbx", "ATLAS.glb", "ATLAS.usdc"}
    model = load_model()
    p = Params.from_dict(summary["params"])
    ref = model.forward(p).vertices
    bind = model.forward(
        Params(shape=p.shape, skeleton=p.skeleton, skeletal_attributes=p.skeletal_attributes), correctives=False
    ).vertices
    smile = model.expression_names.index("mouthSmileLeft")
    for rb in (
        verify.read_usd(files["usd"], [1]),
        verify.read_gltf(files["glb"], bind, [1]),
        verify.read_fbx(files["fbx"], [1], 24, False),
    ):
        assert verify.max_error(rb, [ref]) <= 1e-4, rb.reader
        assert len(rb.joint_names) == 77 and set(model.expression_names) <= set(rb.morph_names), rb.reader
        w = dict(zip(rb.morph_names, rb.morph_weights[0]))
        assert w[model.expression_names[smile]] == pytest.approx(0.35, abs=1e-6), rb.reader
        assert w[ep.CORRECTIVE_TARGET] == pytest.approx(1.0), rb.reader
    usd = verify.read_usd(files["usd"], [1])
    assert usd.info["skeletons"] == 1 and usd.info["animation_bound"]  # the hidden-rig bug is gone
    if verify.find_gltf_validator() is not None:
        issues = verify.validate_gltf(files["glb"])["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0
    fbx = verify.read_fbx(files["fbx"], [1], 24, False)
    assert fbx.info["max_node_scale_deviation"] < 1e-5


def test_headless_artist_controls(model_path, model, tmp_path):
    """--measure / --hand / --lod: the JSON reports the solve, the hands and the LOD; the .blend has them."""
    args = ["--model", model_path, "--preset", model.preset_names[0], "--no-render", "--out", str(tmp_path)]
    args += ["--measure", "height=178,waist=76", "--lod", model.lod_names[-1], "--export", "glb"]
    has_hands = any("thumb" in n for n in model.joint_names)
    if has_hands:
        args += ["--hand", "left=point,right=fist"]
    proc = _run(args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "solving to 2 measurement target(s)" in proc.stdout
    summary = json.loads((tmp_path / "ATLAS.json").read_text())
    m = summary["measure"]
    assert m["all_reached"] and set(m["targets_cm"]) == {"height", "waist"}
    assert abs(summary["measurements_cm"]["height"] - 178) < 0.5 and abs(summary["measurements_cm"]["waist"] - 76) < 0.5
    assert (
        summary["lod"] == model.lod_names[-1] and summary["body_vertices"] == model.lod(model.lod_names[-1])[1].shape[0]
    )
    assert summary["hands"] == ({"left": "point", "right": "fist"} if has_hands else {})
    # the exporter sees the LOD body: a skinned glTF mesh of the LOD's size (UV seams split vertices).
    # (The synthetic test model's LOD is a vertex subset without faces: nothing to export there.)
    if model.lod(model.lod_names[-1])[0].shape[0] > 1:
        import trimesh

        scene = trimesh.load(summary["files"]["glb"])
        meshes = list(scene.geometry.values()) if hasattr(scene, "geometry") else [scene]
        n = sum(len(m.vertices) for m in meshes)
        assert summary["body_vertices"] <= n < min(3 * summary["body_vertices"], model.num_vertices)
