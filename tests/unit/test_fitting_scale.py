"""The fit's working size (no bpy): a photo larger than ``FIT_MAX_SIDE`` is fitted scaled down and the result
mapped back exactly — the same lens at the photo's own resolution projects the model where the working camera
did, scaled about the image centre — and images are box-downscaled band by band."""

import numpy as np
import pytest

from atlas_addon.core import errors
from atlas_addon.core.fitting import (
    FIT_MAX_PIXELS,
    FIT_MAX_SIDE,
    Camera,
    FitInputs,
    FitSettings,
    check_focal_px,
    fit,
    focal_mm_to_px,
    rescale_pixels,
    working_size,
)
from atlas_addon.core.fitting.raster import BoxDownscaler, box_downscale
from atlas_addon.core.fitting.synthetic import look_at, synthetic_scene


def test_working_size():
    assert working_size(640, 480) == (640, 480)
    assert working_size(4032, 3024) == (FIT_MAX_SIDE, round(3024 * FIT_MAX_SIDE / 4032))
    assert working_size(3000, 12000) == (256, 1024)
    # a small person in a big photo keeps min_person_px at the working size
    w, h = working_size(8000, 6000, person_px=200.0, min_person_px=64.0)
    assert w == 2560 and h == 1920
    # ... but never beyond the photo nor FIT_MAX_PIXELS
    assert working_size(800, 600, person_px=10.0, min_person_px=64.0) == (800, 600)
    w, h = working_size(16000, 16000, person_px=64.0, min_person_px=64.0)
    assert w * h <= FIT_MAX_PIXELS * 1.001


def test_rescaled_camera_projects_to_rescaled_pixels():
    rng = np.random.default_rng(1)
    cam = Camera(1234.5, 4032, 3024, look_at(np.array([0.3, -4.0, 1.1]), np.array([0.0, 0.0, 0.9])))
    pts = rng.normal(size=(50, 3)) * 0.5 + [0.0, 0.0, 0.9]
    w, h = working_size(cam.width, cam.height)
    small = cam.rescaled(w, h)
    assert small.focal_mm == pytest.approx(cam.focal_mm)  # the same lens
    np.testing.assert_allclose(small.project(pts), rescale_pixels(cam.project(pts), (4032, 3024), (w, h)), atol=1e-9)
    back = small.rescaled(4032, 3024)
    assert back.focal_px == pytest.approx(cam.focal_px) and (back.width, back.height) == (4032, 3024)


def test_fit_result_rescaled_keeps_the_projection_formula():
    from atlas_addon.core.testing import make_test_model

    model = make_test_model()
    sc = synthetic_scene(model, 4, size=256, fmt="coco17")
    inp = FitInputs(sc.keypoints, 256, 256, focal_px=sc.camera.focal_px)
    res = fit(model, inp, settings=FitSettings(headings=2, pose_iterations=(4, 4, 4), limb_flips=False))
    big = res.rescaled(1024, 1024)
    assert big.camera.width == 1024 and big.keypoint_error_px == pytest.approx(4 * res.keypoint_error_px)
    vis = big.target.visible & np.isfinite(big.projected_keypoints).all(axis=1)
    np.testing.assert_allclose(big.target.xy, rescale_pixels(res.target.xy, (256, 256), (1024, 1024)))
    np.testing.assert_allclose(big.projected_keypoints[vis], 4 * (res.projected_keypoints[vis] - 128) + 512)
    err = np.linalg.norm(big.projected_keypoints[vis] - big.target.xy[vis], axis=1).mean()
    assert err == pytest.approx(big.keypoint_error_px, rel=1e-6)
    assert res.rescaled(256, 256) is res


def test_check_focal_px():
    assert check_focal_px(500) == 500.0 and check_focal_px(np.float32(500.0)) == 500.0
    for bad in ("50", True, None, float("nan"), float("inf"), 0.0, -3.0):
        with pytest.raises(errors.FocalLengthError):
            check_focal_px(bad)
    check_focal_px(focal_mm_to_px(1.0, 640, 480), 640, 480)
    check_focal_px(focal_mm_to_px(5000.0, 640, 480), 640, 480)
    with pytest.raises(errors.FocalLengthError, match="mm lens"):
        check_focal_px(focal_mm_to_px(0.5, 640, 480), 640, 480)


def test_box_downscaler_bands_equal_one_pass():
    rng = np.random.default_rng(2)
    img = rng.random((97, 131, 3)).astype(np.float32)
    one = box_downscale(img, (40, 30))
    d = BoxDownscaler((131, 97), (40, 30), 3)
    for y in range(0, 97, 7):
        d.add(y, img[y : y + 7])
    np.testing.assert_allclose(d.result(), one, atol=1e-6)
    # integer factors: the block means; the image mean is kept
    blocks = img[:96, :130].reshape(48, 2, 65, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(box_downscale(img[:96, :130], (65, 48)), blocks, atol=1e-6)
    assert box_downscale(img, (131, 97)) is not None and np.array_equal(box_downscale(img, (131, 97)), img)
    with pytest.raises(ValueError):
        d2 = BoxDownscaler((10, 10), (5, 5), 1)
        d2.add(3, np.zeros((2, 10, 1)))
    with pytest.raises(ValueError):
        BoxDownscaler((10, 10), (20, 5), 1)
