"""Hand poses (core.hands): presets within the joint limits and mirror-symmetric, blending, and the
hand-pose basis built from them (bpy-free, default body)."""

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import hands as H
from atlas_addon.core.model import default_model_path, load_model
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def body():
    if not default_model_path().is_file():
        pytest.skip("DEFAULT BODY MISSING")
    return load_model()


@pytest.fixture(scope="module")
def basis(body):
    return H.build_hand_basis(body, components=9, samples=1500, seed=3)


def _points(model, pose):
    st = model.skeleton(Params(pose=pose))
    return np.concatenate([st.translations, model.end_site_positions(st)])


def test_layout(body):
    lay = H.hand_layout(body, "left")
    assert len(lay.joints) == 19 and body.joint_names[lay.wrist] == "wrist_l"
    assert [body.joint_names[j] for j in lay.fingers["index"]] == [
        "index_meta_l",
        "index_01_l",
        "index_02_l",
        "index_03_l",
    ]
    assert lay.has_meta["index"] and not lay.has_meta["thumb"]
    assert lay.spread_sign["middle"] == 0.0 and lay.spread_sign["index"] == -lay.spread_sign["pinky"]
    assert body.end_site_names[lay.tips["thumb"] - body.num_joints] == "thumb_end_l"
    assert H.hand_layout(make_test_model(), "left") is None  # no fingers
    with pytest.raises(ValueError):
        H.preset_pose(make_test_model(), "left", "fist")
    with pytest.raises(ValueError):
        H.hand_layout(body, "middle")


@pytest.mark.parametrize("name", H.PRESETS)
def test_presets_within_limits_and_mirror_symmetric(body, name):
    lo = np.asarray(body.arrays["pose_limit_min"], dtype=np.float64)
    hi = np.asarray(body.arrays["pose_limit_max"], dtype=np.float64)
    left = H.preset_pose(body, "left", name)
    right = H.preset_pose(body, "right", name)
    for pose, side in ((left, "left"), (right, "right")):
        lay = H.hand_layout(body, side)
        others = np.setdiff1d(np.arange(body.num_joints), lay.joints)
        assert np.all(pose[others] == 0.0)  # only that hand
        assert np.all(pose >= lo - 1e-9) and np.all(pose <= hi + 1e-9)
    jm = body.mirror()[1]
    np.testing.assert_allclose(right[jm], left * H.MIRROR, atol=1e-6)
    # mirrored fingertips on the symmetric template
    pl, pr = _points(body, left), _points(body, right)
    for f in H.FINGERS:
        a = pl[H.hand_layout(body, "left").tips[f]]
        b = pr[H.hand_layout(body, "right").tips[f]]
        np.testing.assert_allclose(b, a * [-1.0, 1.0, 1.0], atol=1e-6)


def test_presets_do_what_they_say(body):
    lay = H.hand_layout(body, "left")

    def curl(name, finger):
        return float(H.preset_pose(body, "left", name)[list(lay.fingers[finger]), 0].sum())

    for f in ("index", "middle", "ring", "pinky"):
        assert curl("flat", f) < curl("relaxed", f) < curl("grip", f) < curl("fist", f)
    assert curl("point", "index") < 0.2 < curl("point", "middle")
    # open spreads the fingertips apart; the pinch makes the thumb and index tips touch
    tip = lay.tips

    def spread(name):
        p = _points(body, H.preset_pose(body, "left", name))
        return np.linalg.norm(p[tip["index"]] - p[tip["pinky"]])

    assert spread("open") > 1.3 * spread("flat")
    p = _points(body, H.preset_pose(body, "left", "pinch"))
    assert np.linalg.norm(p[tip["thumb"]] - p[tip["index"]]) < 0.006
    assert np.array_equal(H.preset_pose(body, "left", "spread"), H.preset_pose(body, "left", "open"))
    with pytest.raises(ValueError):
        H.preset_pose(body, "left", "wave")


def test_pinch_follows_the_identity(body):
    """The thumb is solved on the identity's own hand: long fingers still meet."""
    attrs = np.zeros(body.num_attributes)
    for n in body.attribute_names:
        if n.startswith("length_index_") and n.endswith("_l"):
            attrs[body.attribute_index(n)] = 0.25
    ident = Params(skeletal_attributes=attrs)
    pose = H.preset_pose(body, "left", "pinch", ident)
    st = body.skeleton(Params(skeletal_attributes=attrs, pose=pose))
    p = np.concatenate([st.translations, body.end_site_positions(st)])
    tip = H.hand_layout(body, "left").tips
    assert np.linalg.norm(p[tip["thumb"]] - p[tip["index"]]) < 0.008


def test_apply_blends_one_hand(body):
    base = Params(pose=np.full((body.num_joints, 3), 0.01))
    lay = H.hand_layout(body, "right")
    fist = H.preset_pose(body, "right", "fist")
    full = H.apply_hand_pose(body, base, "right", "fist", 1.0)
    half = H.apply_hand_pose(body, base, "right", "fist", 0.5)
    none = H.apply_hand_pose(body, base, "right", "fist", 0.0)
    j = list(lay.joints)
    np.testing.assert_allclose(full.pose[j], fist[j], atol=1e-12)
    np.testing.assert_allclose(none.pose, base.resolved(body).pose)
    np.testing.assert_allclose(half.pose[j], 0.5 * (0.01 + fist[j]), atol=1e-12)
    others = np.setdiff1d(np.arange(body.num_joints), j)
    assert np.all(full.pose[others] == 0.01)


def test_basis(body, basis):
    arrays, info = basis
    assert 6 <= info["components"] <= 12 and info["explained_variance"] > 0.95
    model = _with_basis(body, arrays)
    joints, mean, comps = H.hand_basis(model, "left")
    assert comps.shape == (9, 19, 3)
    np.testing.assert_allclose(H.hand_pose_from_coefficients(model, "left", [])[joints], mean)
    # right = mirror of left: the same coefficients give mirrored poses
    jm = body.mirror()[1]
    c = np.random.default_rng(0).normal(size=9)
    pl = H.hand_pose_from_coefficients(model, "left", c)
    pr = H.hand_pose_from_coefficients(model, "right", c)
    np.testing.assert_allclose(pr[jm], pl * H.MIRROR, atol=1e-5)
    # coefficients are in standard deviations of the training poses; projection is the inverse
    np.testing.assert_allclose(H.project_to_basis(model, "left", pl), c, atol=1e-4)
    # every preset is represented by the basis to a few degrees per joint
    for name in H.PRESETS:
        pose = H.preset_pose(body, "left", name)
        rec = H.hand_pose_from_coefficients(model, "left", H.project_to_basis(model, "left", pose))
        assert np.sqrt(np.mean((rec[joints] - pose[joints]) ** 2)) < 0.08, name
    # deterministic
    again, _ = H.build_hand_basis(body, components=9, samples=1500, seed=3)
    assert all(np.array_equal(arrays[k], again[k]) for k in arrays)


def _with_basis(body, arrays):
    from atlas_addon.core.model import Model

    a = {k: v for k, v in body.arrays.items() if not k.startswith("hand_pca_")}
    a.update(arrays)
    return Model.from_arrays(a, body.metadata)
