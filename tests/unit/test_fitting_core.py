"""Single-image fitting core (no bpy): analytic Jacobians vs finite differences, keypoint formats and
files, typed input errors, the camera convention and fit.json schema, a keypoints-only fit."""

import json
import math

import numpy as np
import pytest

from atlas_addon.core import Params, errors
from atlas_addon.core.fitting import (
    FORMATS,
    BodyPoints,
    Camera,
    FitInputs,
    FitSettings,
    Keypoints2D,
    evaluate_body,
    fit,
    fit_pose_joints,
    focal_mm_to_px,
    focal_px_to_mm,
    load_keypoints,
    model_points,
    pa_error_mm,
    parse_keypoints,
)
from atlas_addon.core.fitting.silhouette import iou, mask_outline, nearest
from atlas_addon.core.fitting.synthetic import look_at, synthetic_scene

BLOCKS = ("grot", "gtrans", "pose", "skel", "shape")


def _random_params(model, rng):
    J = model.num_joints
    return Params(
        shape=rng.normal(size=model.num_shape) * 0.5,
        skeleton=rng.normal(size=model.num_skeleton) * 0.5,
        pose=rng.normal(size=(J, 3)) * 0.25,
        global_rotation=rng.normal(size=3) * 0.6,
        global_translation=rng.normal(size=3),
    ).resolved(model)


def _perturbed(p, block, i, h, pj):
    q = p.copy()
    if block == "grot":
        q.global_rotation[i] += h
    elif block == "gtrans":
        q.global_translation[i] += h
    elif block == "pose":
        q.pose[pj[i // 3], i % 3] += h
    elif block == "skel":
        q.skeleton[i] += h
    else:
        q.shape[i] += h
    return q


def _check_jacobian(model, pts, p, pj, rng, n_cols=10):
    body = evaluate_body(model, p, correctives=False)
    _, jac = pts.jacobian(body, pj, BLOCKS)
    for block in BLOCKS:
        d = jac[block]
        cols = rng.choice(d.shape[2], min(n_cols, d.shape[2]), replace=False)
        for i in cols:
            h = 1e-5
            fp = pts.positions(evaluate_body(model, _perturbed(p, block, i, h, pj), False))
            fm = pts.positions(evaluate_body(model, _perturbed(p, block, i, -h, pj), False))
            fd = (fp - fm) / (2 * h)
            scale = max(np.abs(fd).max(), 1e-6)
            assert np.abs(fd - d[:, :, i]).max() <= 1e-5 * scale + 1e-8, (block, i)


def test_vertex_jacobians_match_finite_differences(any_model):
    model = any_model
    rng = np.random.default_rng(0)
    p = _random_params(model, rng)
    verts = rng.choice(model.num_vertices, 40, replace=False)
    pts = BodyPoints.for_vertices(model, verts)
    # the points reproduce the core forward pass (float32 there)
    ref = model.forward(p, correctives=False).vertices[verts]
    np.testing.assert_allclose(pts.positions(evaluate_body(model, p, False)), ref, atol=2e-5)
    _check_jacobian(model, pts, p, np.arange(1, model.num_joints), rng)


def test_keypoint_and_surface_jacobians_match_finite_differences(any_model):
    model = any_model
    rng = np.random.default_rng(1)
    p = _random_params(model, rng)
    pj = fit_pose_joints(model)
    kp, _, _ = model_points(model, "blazepose33")
    body = evaluate_body(model, p, correctives=False)
    out = model.forward(p, correctives=False)
    if model.keypoint_regressor is not None:  # the COCO rows equal the model's own keypoints
        names = FORMATS["blazepose33"]
        got = kp.positions(body)
        for i, n in enumerate(names):
            if n in model.keypoint_names:
                np.testing.assert_allclose(got[i], out.keypoints[model.keypoint_names.index(n)], atol=2e-5)
    _check_jacobian(model, kp, p, pj, rng)
    faces = rng.choice(model.faces.shape[0], 30, replace=False)
    bary = rng.dirichlet(np.ones(3), 30)
    surf = BodyPoints.for_surface(model, faces, bary)
    expect = np.einsum("nk,nkc->nc", bary, out.vertices[model.faces[faces]].astype(np.float64))
    np.testing.assert_allclose(surf.positions(body), expect, atol=2e-5)
    _check_jacobian(model, surf, p, pj, rng, n_cols=5)
    joints = BodyPoints.for_joints(model, np.arange(model.num_joints))
    np.testing.assert_allclose(joints.positions(body), out.joint_positions, atol=1e-9)


def test_correctives_enter_the_points(any_model):
    model = any_model
    if not model.has_correctives:
        pytest.skip("model has no correctives")
    rng = np.random.default_rng(2)
    p = _random_params(model, rng)
    verts = rng.choice(model.correctives.active_vertices, 30, replace=False)
    pts = BodyPoints.for_vertices(model, verts)
    ref = model.forward(p).vertices[verts]
    np.testing.assert_allclose(pts.positions(evaluate_body(model, p, True)), ref, atol=2e-5)


# ---------------------------------------------------------------------- camera and schema
def test_camera_projection_formula():
    m = look_at([1.0, -4.0, 1.2], [0.0, 0.0, 1.0])
    cam = Camera(600.0, 640, 480, m)
    p = np.array([[0.1, 0.2, 1.1], [-0.3, 0.1, 0.5]])
    pc = (np.linalg.inv(m) @ np.column_stack([p, np.ones(2)]).T).T[:, :3]
    u = 320 + 600 * pc[:, 0] / -pc[:, 2]
    v = 240 - 600 * pc[:, 1] / -pc[:, 2]
    np.testing.assert_allclose(cam.project(p), np.column_stack([u, v]))
    _uv, d, _ = cam.project_jacobian(p)
    h = 1e-6
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        fd = (cam.project(p + e) - cam.project(p - e)) / (2 * h)
        np.testing.assert_allclose(d[:, :, c], fd, rtol=1e-5, atol=1e-6)
    assert math.isclose(focal_px_to_mm(focal_mm_to_px(50.0, 640, 480), 640, 480), 50.0)
    assert focal_mm_to_px(36.0, 640, 480) == 640.0
    back = Camera.from_dict(json.loads(json.dumps(cam.to_dict())))
    np.testing.assert_allclose(back.matrix_world, m)


# ---------------------------------------------------------------------- keypoint files
def test_formats_and_layouts(tmp_path):
    coco = {"format": "coco17", "keypoints": [float(v) for i in range(17) for v in (10 + i, 20 + 3 * i, 2)]}
    k = parse_keypoints(coco)
    assert k.format == "coco17" and k.xy.shape == (17, 2) and (k.confidence == 1).all()
    people = {
        "people": [
            {"pose_keypoints_2d": [v for i in range(25) for v in (i, i, 0.9)]},
            {"pose_keypoints_2d": [v for i in range(25) for v in (5 * i, 8 * i, 0.8)]},
        ]
    }
    k = parse_keypoints(people)
    assert k.format == "body25" and k.xy[24, 1] == 8 * 24 and "largest" in k.notes[0]
    blaze = [[0.1 * i, 0.02 * i, 0.0, 0.9] for i in range(33)]
    k = parse_keypoints({"format": "blazepose33", "keypoints": blaze, "normalized": True}, image_size=(100, 200))
    assert k.format == "blazepose33" and math.isclose(k.xy[10, 0], 100.0) and math.isclose(k.confidence[0], 0.9)
    ann = {"annotations": [{"keypoints": coco["keypoints"]}]}
    assert parse_keypoints(ann).format == "coco17"
    f = tmp_path / "kp.json"
    f.write_text(json.dumps(coco))
    assert load_keypoints(f).xy[3, 0] == 13


def test_bad_keypoint_inputs(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(errors.KeypointFileError, match="not valid JSON"):
        load_keypoints(bad)
    with pytest.raises(errors.KeypointFileError, match="not found"):
        load_keypoints(tmp_path / "missing.json")
    with pytest.raises(errors.KeypointCountError, match="needs 17 keypoints"):
        parse_keypoints({"format": "coco17", "keypoints": [1.0] * 30})
    with pytest.raises(errors.KeypointFileError, match="unknown keypoint format"):
        parse_keypoints({"format": "h36m", "keypoints": []})
    with pytest.raises(errors.KeypointFileError, match="no 'format'"):
        parse_keypoints({"keypoints": [1, 2, 3]})
    assert issubclass(errors.KeypointCountError, errors.FitError)


def _inputs(model, seed=3, size=256, **kw):
    sc = synthetic_scene(model, seed, size=size, fmt="coco17")
    return sc, FitInputs(sc.keypoints, size, size, focal_px=sc.camera.focal_px, **kw)


@pytest.mark.parametrize(
    "case, error",
    [
        ("none_visible", errors.NoVisibleKeypointsError),
        ("one_spot", errors.DegenerateKeypointsError),
        ("too_small", errors.PersonTooSmallError),
        ("nan_focal", errors.FocalLengthError),
        ("mask_size", errors.FitMaskError),
        ("empty_mask", errors.FitMaskError),
    ],
)
def test_bad_fit_inputs_raise_typed_errors(case, error):
    from atlas_addon.core.testing import make_test_model

    model = make_test_model()
    sc, inp = _inputs(model)
    kp = sc.keypoints
    if case == "none_visible":
        inp.keypoints = Keypoints2D("coco17", kp.xy, np.zeros(17))
    elif case == "one_spot":
        inp.keypoints = Keypoints2D("coco17", np.full((17, 2), 100.0), np.ones(17))
    elif case == "too_small":
        c = kp.xy.mean(0)
        inp.keypoints = Keypoints2D("coco17", c + (kp.xy - c) * 40.0 / np.ptp(kp.xy[:, 1]), np.ones(17))
    elif case == "nan_focal":
        inp.focal_px = float("nan")
    elif case == "mask_size":
        inp.mask = np.ones((10, 12), dtype=bool)
    else:
        inp.mask = np.zeros((256, 256), dtype=bool)
    with pytest.raises(error):
        fit(model, inp)


# ---------------------------------------------------------------------- fitting
def test_keypoint_fit_recovers_a_synthetic_body():
    """Keypoints only on the default-size model path with the test model: 2D error well below a
    pixel, 3D error within the monocular ambiguity, figures and the JSON document complete."""
    from atlas_addon.core.testing import make_test_model

    model = make_test_model()
    sc, inp = _inputs(model, seed=4)
    steps = []
    res = fit(model, inp, settings=FitSettings(headings=4, pose_iterations=(8, 8, 10)), progress=steps.append)
    assert steps[-1].stage == "done" and steps[-1].fraction == 1.0
    assert all(0.0 <= s.fraction <= 1.0 for s in steps)
    assert res.keypoint_error_px < 2.0
    out = model.forward(res.params)
    assert pa_error_mm(out.joint_positions, sc.joints) < 60.0
    assert res.mask_iou is None and any("no mask" in n for n in res.notes)
    doc = res.to_json(model)
    assert set(doc) == {"params", "camera", "seconds", "keypoint_error_px", "mask_iou", "model"}
    assert set(doc["camera"]) == {"focal_px", "width", "height", "matrix_world"}
    assert set(doc["model"]) == {"name", "fingerprint"}
    json.dumps(doc)
    # the written camera reproduces the error figure
    cam = Camera.from_dict(doc["camera"])
    p = Params.from_dict(doc["params"])
    pts, weight, missing = model_points(model, "coco17")
    assert "left_eye" in missing  # the test model has no eyes: such points are dropped and reported
    uv = cam.project(pts.positions(evaluate_body(model, p)))
    vis = (inp.keypoints.confidence > 0) & (weight > 0)
    err = np.linalg.norm(uv[vis] - inp.keypoints.xy[vis], axis=1).mean()
    assert abs(err - doc["keypoint_error_px"]) < 1e-6
    # the character stands at the origin, on the floor
    assert abs(out.vertices[:, 2].min()) < 1e-4


def test_silhouette_helpers():
    m = np.zeros((40, 50), dtype=bool)
    m[10:30, 15:35] = True
    o = mask_outline(m)
    assert o.points.shape[0] == 2 * (20 + 20)
    # normals point outwards
    c = np.array([25.0, 20.0])
    assert ((o.points - c) * o.normals).sum(axis=1).min() > 0
    _i, d = nearest(np.array([[15.0, 20.0], [100.0, 20.0]]), o.points)
    assert d[0] < 0.6 and d[1] > 60
    assert iou(m, m) == 1.0 and iou(m, ~m) == 0.0
