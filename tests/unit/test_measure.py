"""Measurements from the skeleton (bpy-free)."""

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core.measure import Measurer, measure
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


def _mesh_height(model, p):
    q = p.resolved(model)
    q.pose[:] = 0
    v = model.forward(q, correctives=False).vertices
    return float(v[:, 2].max() - v[:, 2].min())


def test_mean_body(model):
    m = Measurer(model).measure(Params())
    pos = model.joint_rest_matrices[:, :3, 3]
    sl, sr = model.joint_index("shoulder_l"), model.joint_index("shoulder_r")
    assert m.shoulder_width == pytest.approx(np.linalg.norm(pos[sl] - pos[sr]))
    # arm span = shoulder distance + shoulder->elbow->wrist->hand end, both sides
    st = model.skeleton(Params())
    ends = model.end_site_positions(st)
    tip = ends[model.end_site_names.index("hand_l_end")]
    el, wr = pos[model.joint_index("elbow_l")], pos[model.joint_index("wrist_l")]
    arm = np.linalg.norm(el - pos[sl]) + np.linalg.norm(wr - el) + np.linalg.norm(tip - wr)
    assert m.arm_span == pytest.approx(m.shoulder_width + 2 * arm)
    # calibration: the mean body's height equals its mesh height
    assert m.height == pytest.approx(_mesh_height(model, Params()), abs=1e-6)
    # leg length: hip joint height above the sole
    v = model.forward(Params(), correctives=False).vertices
    assert m.leg_length == pytest.approx(pos[model.joint_index("hip_l"), 2] - v[:, 2].min(), abs=1e-6)


@pytest.mark.parametrize("skel", [[1.0], [-1.5], [0.0, 2.0, -1.0], [2.0, 0.0, 2.0]])
def test_height_tracks_the_mesh(model, skel):
    p = Params(skeleton=skel)
    got = measure(model, p).height
    assert got == pytest.approx(_mesh_height(model, p), abs=0.01)  # within 1 cm


def test_monotonic_and_independent_of_pose(model):
    a = measure(model, Params(skeleton=[-1.0]))
    b = measure(model, Params(skeleton=[1.0]))
    assert b.height > a.height and b.arm_span > a.arm_span and b.leg_length > a.leg_length
    c = measure(model, Params(skeleton=[1.0], pose=np.full((model.num_joints, 3), 0.3), global_translation=[1, 2, 3]))
    assert c == b
    # surface parameters do not change skeleton measurements
    assert measure(model, Params(skeleton=[1.0], shape=[3.0, -2.0])) == b


def test_arm_length_attribute_changes_span_only(model):
    base = measure(model, Params())
    attrs = np.zeros(model.num_attributes)
    attrs[model.attribute_index("length_lowerarm_l")] = 0.2
    attrs[model.attribute_index("length_lowerarm_r")] = 0.2
    m = measure(model, Params(skeletal_attributes=attrs))
    pos = model.joint_rest_matrices[:, :3, 3]
    fore = np.linalg.norm(pos[model.joint_index("wrist_l")] - pos[model.joint_index("elbow_l")])
    assert m.arm_span - base.arm_span == pytest.approx(2 * 0.2 * fore, rel=1e-6)
    assert m.shoulder_width == pytest.approx(base.shoulder_width)
    assert m.leg_length == pytest.approx(base.leg_length)


def test_cache(model):
    mm = Measurer(model)
    a = mm.measure(Params(skeleton=[0.3]))
    assert mm.measure(Params(skeleton=[0.3])) is a
    assert mm.measure(Params(skeleton=[0.31])) is not a
    for k in range(Measurer.CACHE_SIZE + 5):
        mm.measure(Params(skeleton=[k * 0.01]))
    assert len(mm._cache) == Measurer.CACHE_SIZE
    d = a.cm()
    assert set(d) == {"height", "arm_span", "leg_length", "shoulder_width"}
    assert d["height"] == pytest.approx(100 * a.height)


def test_default_body_presets_are_plausible():
    from atlas_addon.core.model import default_model_path, load_model

    if not default_model_path().is_file():
        pytest.skip("DEFAULT BODY MISSING: atlas_addon/data/atlas_default.npz not built")
    m = load_model()
    mean = measure(m, Params())
    assert 1.55 < mean.height < 1.85 and 0.25 < mean.shoulder_width < 0.45
    assert 0.9 < mean.arm_span / mean.height < 1.1 and 0.4 < mean.leg_length / mean.height < 0.6
    # the mean body's height equals its mesh height (calibration), presets span a realistic range
    assert mean.height == pytest.approx(_mesh_height(m, Params()), abs=1e-4)
    heights = {n: measure(m, p).height for n, p in m.presets.items()}
    assert 1.4 < min(heights.values()) < max(heights.values()) < 2.1
    for n, p in m.presets.items():  # skeleton-based height tracks the mesh within 1.5 cm
        assert heights[n] == pytest.approx(_mesh_height(m, p), abs=0.015), n
