"""Single-image fitting in Blender: the Workbench id renderer, api.fit_image end to end on a
rendered synthetic scene (256², loose tolerances), the operator in background mode, cancel and bad
inputs leaving everything as it was, the Fit panel, and headless/fit_image.py (fit.json schema and
projection formula)."""

import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from atlas_addon import api, character
from atlas_addon.core import Params, errors, load_model
from atlas_addon.core.fitting import Camera, FitSettings, evaluate_body, model_points, pa_error_mm
from atlas_addon.core.fitting.synthetic import synthetic_scene
from atlas_addon.fit import detect, images
from atlas_addon.fit.render import SCENE_NAME, MaskRenderer
from atlas_addon.operators import base as op_base

ROOT = Path(__file__).resolve().parents[2]
SIZE = 256


def _write_scene(model, out: Path, seed: int, fmt: str = "coco17"):
    """photo.png (flat colours), mask.png, kp.json of a synthetic scene; returns the scene."""
    sc = synthetic_scene(model, seed, size=SIZE, fmt=fmt)
    with MaskRenderer(model, SIZE, SIZE) as r:
        ids = r(sc.vertices, sc.camera)
    mask = ids >= 0
    photo = np.full((SIZE, SIZE, 3), 0.25, dtype=np.float32)
    photo[mask] = (0.85, 0.7, 0.6)
    out.mkdir(parents=True, exist_ok=True)
    images.write_png(out / "photo.png", photo)
    images.write_png(out / "mask.png", np.repeat(mask[:, :, None].astype(np.float32), 3, axis=2))
    (out / "kp.json").write_text(json.dumps(sc.keypoints.to_dict()))
    sc.mask = mask
    sc.dir = out
    return sc


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory, test_model_path):
    bpy.ops.wm.read_homefile(use_empty=True)
    return _write_scene(load_model(test_model_path), tmp_path_factory.mktemp("fit_small"), seed=11)


def _files(sc):
    return str(sc.dir / "photo.png"), str(sc.dir / "mask.png"), str(sc.dir / "kp.json")


def _state():
    """What a failed or cancelled fit must leave untouched."""
    sc = bpy.context.scene
    r = sc.render
    return (
        sorted(o.name for o in bpy.data.objects),
        sorted(s.name for s in bpy.data.scenes),
        len(bpy.data.meshes),
        len(bpy.data.cameras),
        (r.engine, r.resolution_x, r.resolution_y, r.filepath, r.film_transparent),
        sc.camera.name if sc.camera else None,
        sorted(o.name for o in bpy.context.selected_objects),
        bpy.context.view_layer.objects.active.name if bpy.context.view_layer.objects.active else None,
    )


def test_renderer_ids_match_the_projection_and_leave_the_scene_alone(test_model_path):
    model = load_model(test_model_path)
    sc = synthetic_scene(model, 3, size=SIZE)
    before = _state()
    with MaskRenderer(model, SIZE, SIZE) as r:
        ids = r(sc.vertices, sc.camera)
        assert SCENE_NAME in bpy.data.scenes
    assert _state() == before
    assert ids.shape == (SIZE, SIZE) and (ids >= 0).mean() > 0.02
    ys, xs = np.nonzero(ids >= 0)
    c = np.stack([xs + 0.5, ys + 0.5], axis=1)
    tri = sc.camera.project(sc.vertices)[model.faces[ids[ys, xs]]]

    def cross(a, b):
        return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]

    s = [np.sign(cross(tri[:, (k + 1) % 3] - tri[:, k], c - tri[:, k])) for k in range(3)]
    inside = ((s[0] >= 0) & (s[1] >= 0) & (s[2] >= 0)) | ((s[0] <= 0) & (s[1] <= 0) & (s[2] <= 0))
    assert inside.mean() > 0.99  # the pixel centre lies in the triangle Blender reports


def test_fit_default_body_end_to_end(tmp_path):
    model = load_model()
    sc = _write_scene(model, tmp_path, seed=5, fmt="blazepose33")
    photo, mask, kp = _files(sc)
    steps = []
    fast = FitSettings(headings=4, silhouette_rounds=4)
    res = api.fit_image(None, photo, mask, kp, focal_px=sc.camera.focal_px, settings=fast, progress=steps.append)
    assert {s.stage for s in steps} >= {"camera", "skeleton", "silhouette", "done"}
    rig = res.applied_to
    assert character.is_rig(rig) and api.model_of(rig) is model
    assert res.keypoint_error_px < 3.0 and res.mask_iou > 0.9
    out = model.forward(res.params)
    assert pa_error_mm(out.joint_positions, sc.joints) < 60.0
    assert api.get_params(rig).allclose(res.params, atol=1e-5)
    cam = rig.atlas.fit.camera
    assert cam is not None and cam.name == "ATLAS_fit_camera" and cam.type == "CAMERA"
    np.testing.assert_allclose(np.array(cam.matrix_world), res.camera.matrix_world, atol=1e-5)
    assert abs(cam.data.lens - res.camera.focal_px * 36.0 / SIZE) < 1e-4
    assert cam.data.background_images[0].image.filepath.endswith("photo.png")
    f = rig.atlas.fit
    assert f.has_fit and abs(f.mask_iou - res.mask_iou) < 1e-6 and f.width == SIZE
    # Blender's evaluated body is what the solver fitted
    np.testing.assert_allclose(api.evaluated_vertices(rig), out.vertices, atol=2e-4)


def test_fit_existing_character_keeps_expression_and_fingers(small_scene, test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    model = api.model_of(rig)
    p = api.get_params(rig)
    p.expression[:] = 0.4
    api.set_params(rig, p)
    photo, mask, kp = _files(small_scene)
    fast = FitSettings.for_photos(headings=4, silhouette_rounds=3)
    res = api.fit_image(rig, photo, mask, kp, focal_px=small_scene.camera.focal_px, settings=fast)
    q = api.get_params(rig)
    assert res.applied_to == rig
    np.testing.assert_allclose(q.expression, 0.4, atol=1e-6)
    assert res.mask_iou > 0.85 and res.keypoint_error_px < 3.0
    assert len(api.find_characters()) == 1
    assert q.allclose(Params(**{**res.params.__dict__, "expression": q.expression}), atol=1e-5)
    assert model.num_joints == q.pose.shape[0]


def test_fitting_a_duplicate_leaves_the_originals_camera_alone(small_scene, test_model_path):
    """Shift+D copies the character's pointer to its ATLAS_fit_camera: fitting the copy used to move the original's
    camera (which then no longer matched the original's photo)."""
    rig = api.create_human(bpy.context, model=test_model_path)
    photo, _mask, kp = _files(small_scene)
    fast = FitSettings(headings=2, pose_iterations=(4, 4, 4), limb_flips=False, use_mask=False)
    f = small_scene.camera.focal_px
    api.fit_image(rig, photo, None, kp, focal_px=f, settings=fast)
    cam = rig.atlas.fit.camera
    before = (np.array(cam.matrix_world), cam.data.lens)
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (rig, character.body_of(rig)))
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.duplicate_move()
    copy = next(o for o in bpy.context.selected_objects if character.is_rig(o))
    assert copy is not rig and copy.atlas.fit.camera == cam  # the pointer was copied
    api.fit_image(copy, photo, None, kp, focal_px=2 * f, settings=fast)
    assert copy.atlas.fit.camera != cam and copy.atlas.fit.camera.data.lens == pytest.approx(2 * before[1])
    assert rig.atlas.fit.camera == cam and cam.data.lens == pytest.approx(before[1])
    np.testing.assert_allclose(np.array(cam.matrix_world), before[0], atol=1e-6)


def test_operator_completes_in_background(small_scene, test_model_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    photo, mask, kp = _files(small_scene)
    s = bpy.context.scene.atlas.fit
    s.image_path, s.mask_path, s.keypoints_path = photo, mask, kp
    s.estimate_focal = False
    s.focal_mm = small_scene.camera.focal_mm
    assert bpy.ops.atlas.fit_image() == {"FINISHED"}
    assert rig.atlas.fit.has_fit and rig.atlas.fit.mask_iou > 0.85
    assert bpy.ops.atlas.fit_use_camera() == {"FINISHED"}
    assert bpy.context.scene.camera == rig.atlas.fit.camera
    assert bpy.context.scene.render.resolution_x == SIZE


def test_cancel_leaves_the_character_exactly_as_before(small_scene, test_model_path, rng):
    rig = api.create_human(bpy.context, model=test_model_path)
    model = api.model_of(rig)
    p = api.get_params(rig)
    p.shape[:] = 0.3
    p.pose[5] = (0.2, 0.1, -0.1)
    p.global_translation[:] = (0.5, 0.2, 0.0)
    api.set_params(rig, p)
    before_params = api.get_params(rig)
    before = _state()
    photo, mask, kp = _files(small_scene)
    gen = api.iter_fit_image(rig, photo, mask, kp, focal_px=small_scene.camera.focal_px)
    for step in gen:  # as the modal operator does, until the silhouette stage renders
        if step.stage == "silhouette":
            break
    assert SCENE_NAME in bpy.data.scenes
    gen.close()  # Esc
    assert _state() == before
    assert api.get_params(rig).allclose(before_params, atol=0)
    assert not rig.atlas.fit.has_fit and "ATLAS_fit_camera" not in bpy.data.objects
    assert model.num_joints == before_params.pose.shape[0]


def test_bad_inputs_raise_typed_errors_and_change_nothing(small_scene, test_model_path, tmp_path):
    rig = api.create_human(bpy.context, model=test_model_path)
    photo, _mask, kp = _files(small_scene)
    other = tmp_path / "other_mask.png"
    images.write_png(other, np.ones((20, 30, 3), dtype=np.float32))
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "coco17", "keypoints": [1, 2')
    short = tmp_path / "short.json"
    short.write_text(json.dumps({"format": "coco17", "keypoints": [1.0] * 12}))
    notimg = tmp_path / "not_an_image.png"
    notimg.write_bytes(b"hello")
    before = _state()
    cases = [
        (dict(image=str(tmp_path / "missing.png"), keypoints=kp), errors.FitImageError, "not found"),
        (dict(image=str(notimg), keypoints=kp), errors.FitImageError, "cannot read"),
        (dict(image=photo, mask=str(other), keypoints=kp), errors.FitMaskError, "30×20"),
        (dict(image=photo, keypoints=str(broken)), errors.KeypointFileError, "not valid JSON"),
        (dict(image=photo, keypoints=str(short)), errors.KeypointCountError, "needs 17"),
        (dict(image=photo, keypoints=kp, focal_px=float("nan")), errors.FocalLengthError, "focal"),
    ]
    for kwargs, err, msg in cases:
        with pytest.raises(err, match=msg):
            api.fit_image(rig, **kwargs)
        assert _state() == before
    if not detect.detector_available():
        with pytest.raises(errors.DetectorUnavailableError, match=r"mediapipe==0\.10\.21"):
            api.fit_image(rig, photo)
    assert not rig.atlas.fit.has_fit
    # the operator reports instead of raising
    op_base.RERAISE = False
    s = bpy.context.scene.atlas.fit
    s.image_path, s.keypoints_path = str(tmp_path / "missing.png"), kp
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.atlas.fit_image()
    assert _state() == before


def test_fit_panel(small_scene, test_model_path):
    from test_panels import _context, _draw

    from atlas_addon.ui.panels import ATLAS_PT_fit

    lay = _draw(ATLAS_PT_fit, _context(None))
    assert [o.idname for o in lay.operators()] == ["atlas.fit_image"]
    assert {e.args[1] for e in lay.props()} >= {"image_path", "mask_path", "keypoints_path", "focal_mm"}
    rig = api.create_human(bpy.context, model=test_model_path)
    f = rig.atlas.fit
    f.has_fit, f.keypoint_error_px, f.mask_iou, f.seconds, f.width, f.height = True, 1.25, 0.97, 3.2, 640, 480
    lay = _draw(ATLAS_PT_fit, _context(rig))
    labels = lay.labels()
    assert "1.2 px" in labels and "0.970" in labels and "640×480 px" in labels


def _project_by_hand(doc, model):
    """(model keypoints (N, 3), their pixels by the issue's formula applied to fit.json's camera)."""
    cam = doc["camera"]
    pts, _weight, _ = model_points(model, "coco17")
    X = pts.positions(evaluate_body(model, Params.from_dict(doc["params"])))
    M = np.asarray(cam["matrix_world"])
    pc = (np.linalg.inv(M) @ np.column_stack([X, np.ones(len(X))]).T).T
    f, W, H = cam["focal_px"], cam["width"], cam["height"]
    return X, np.stack([W / 2 + f * pc[:, 0] / -pc[:, 2], H / 2 - f * pc[:, 1] / -pc[:, 2]], axis=1)


def _check_projection_formula(doc, model, kp_file, uv, rel=1e-3):
    """The hand-projected fitted keypoints reproduce fit.json's keypoint_error_px against the file's keypoints."""
    _pts, weight, _ = model_points(model, "coco17")
    t = np.asarray(json.loads(Path(kp_file).read_text())["keypoints"]).reshape(-1, 3)
    vis = (t[:, 2] > 0) & (weight > 0)
    err = np.linalg.norm(uv[vis] - t[vis, :2], axis=1).mean()
    assert abs(err - doc["keypoint_error_px"]) < max(1e-3, rel * err)


def test_headless_fit_of_a_huge_photo(small_scene, test_model_path, tmp_path):
    """A 4096² photo and mask (small PNGs: flat colours) are fitted at the working size in bounded memory (the
    whole photo used to be decoded as floats and every mask rendered at full size: ~2.5 GB here, 11 GB for a
    10000² PNG of 97 KB), and fit.json's camera is the photo's own, exact under the projection formula."""
    import OpenImageIO as oiio

    k = 16
    N = SIZE * k
    photo, mask = tmp_path / "huge.png", tmp_path / "huge_mask.png"
    for path, small in ((photo, images.read_image(_files(small_scene)[0])), (mask, small_scene.mask[:, :, None])):
        rows = np.repeat((np.asarray(small, dtype=np.float32) * 255).astype(np.uint8), k, axis=1)
        out = oiio.ImageOutput.create(str(path))
        out.open(str(path), oiio.ImageSpec(N, N, rows.shape[2], "uint8"))
        for y in range(SIZE):
            out.write_scanlines(y * k, (y + 1) * k, 0, np.repeat(rows[y : y + 1], k, axis=0))
        out.close()
    t = np.asarray(small_scene.keypoints.to_dict()["keypoints"]).reshape(-1, 3)
    t[:, :2] = (t[:, :2] - SIZE / 2) * k + N / 2
    kp = tmp_path / "huge_kp.json"
    kp.write_text(json.dumps({"format": "coco17", "keypoints": t.reshape(-1).tolist()}))
    out = tmp_path / "out"
    args = [str(photo), "--out", str(out), "--mask", str(mask), "--keypoints", str(kp), "--model", test_model_path]
    args += ["--focal-px", str(small_scene.camera.focal_px * k)]
    # The job ends in os._exit (atlas_addon/bpy_exit.py), so it prints its own peak RSS.
    proc = subprocess.run(
        [sys.executable, str(ROOT / "headless" / "fit_image.py"), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert f"fitted at 1024×1024 px (the photo is {N}×{N} px)" in proc.stdout
    peak = float(proc.stdout.rsplit("(peak RSS ", 1)[1].split()[0])
    assert peak < 1500, peak  # the RAM goal; ~0.97 GB measured (was ~2.8 GB)
    doc = json.loads((out / "fit.json").read_text())
    assert (doc["camera"]["width"], doc["camera"]["height"]) == (N, N) and doc["mask_iou"] > 0.85
    assert doc["camera"]["focal_px"] == pytest.approx(small_scene.camera.focal_px * k)
    _X, uv = _project_by_hand(doc, load_model(test_model_path))
    _check_projection_formula(doc, load_model(test_model_path), kp, uv)
    assert images.image_size(out / "overlay.png") == (1024, 1024)  # drawn at the size the fit ran at


def test_headless_fit_image(small_scene, test_model_path, tmp_path):
    photo, mask, kp = _files(small_scene)
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "headless" / "fit_image.py"),
            photo,
            "--out",
            str(out),
            "--mask",
            mask,
            "--keypoints",
            kp,
            "--focal-px",
            str(small_scene.camera.focal_px),
            "--model",
            test_model_path,
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "% silhouette" in proc.stdout and "wrote" in proc.stdout
    doc = json.loads((out / "fit.json").read_text())
    assert set(doc) == {"params", "camera", "seconds", "keypoint_error_px", "mask_iou", "model"}
    cam = doc["camera"]
    assert set(cam) == {"focal_px", "width", "height", "matrix_world"} and (cam["width"], cam["height"]) == (SIZE, SIZE)
    assert np.asarray(cam["matrix_world"]).shape == (4, 4) and doc["mask_iou"] > 0.85
    model = load_model(test_model_path)
    assert doc["model"]["name"] == model.name and doc["model"]["fingerprint"]
    # the projection formula of the issue, applied by hand to the written camera
    X, uv = _project_by_hand(doc, model)
    M = np.asarray(cam["matrix_world"])
    f, W, H = cam["focal_px"], cam["width"], cam["height"]
    _check_projection_formula(doc, model, kp, uv)
    ov = images.read_image(out / "overlay.png")
    assert ov.shape == (SIZE, SIZE, 3)
    assert (np.abs(ov - images.read_image(photo)).sum(axis=2) > 0.1).sum() > 100  # something is drawn
    # fit.blend: the camera is the scene camera at the photo's resolution
    bpy.ops.wm.open_mainfile(filepath=str(out / "fit.blend"))
    scene = bpy.context.scene
    assert scene.camera.name == "ATLAS_fit_camera" and scene.render.resolution_x == SIZE
    np.testing.assert_allclose(np.array(scene.camera.matrix_world), M, atol=1e-5)
    got = Camera(f, W, H, np.array(scene.camera.matrix_world))
    np.testing.assert_allclose(got.project(X), uv, atol=1e-3)


@pytest.mark.parametrize("name", ["astronaut.png"])
def test_real_photo_with_frozen_detector_keypoints(name):
    """A real (public-domain / CC0) photo with the MediaPipe landmarks frozen as a fixture (no
    mediapipe needed): a partly visible person, keypoints only, focal estimated."""
    photo = ROOT / "tools" / "fit_photos" / name
    kp = ROOT / "tests" / "data" / "fit" / f"{name.split('.')[0]}.blazepose33.json"
    fast = FitSettings.for_photos(headings=4, focal_grid_mm=(35.0, 70.0))
    res = api.fit_image(None, str(photo), keypoints=str(kp), settings=fast)
    assert res.mask_iou is None and res.focal_estimated
    assert res.keypoint_error_px < 20.0  # on a 512² photo with a hand-held detector's landmarks
    out = load_model().forward(res.params)
    assert np.isfinite(out.vertices).all() and abs(out.vertices[:, 2].min()) < 1e-3
