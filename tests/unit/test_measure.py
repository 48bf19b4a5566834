"""Body measurements (core.measure): geometry on known shapes, the table on both models, analytic
Jacobians, and the solver that meets measurement targets (bpy-free)."""

import numpy as np
import pytest

from atlas_addon.core import Params, ParamsError
from atlas_addon.core.measure import (
    MEASUREMENT_NAMES,
    Measurer,
    measure,
    measurer_for,
    parse_targets,
    solve_measurements,
)
from atlas_addon.core.measure import geometry as G
from atlas_addon.core.testing import make_test_model, mirror_params


@pytest.fixture(scope="module")
def model():
    return make_test_model()


def _cylinder(radius=0.2, n=24, rings=5, height=1.0, x0=0.0):
    """A capped-free cylinder mesh around the z axis (vertices, triangles)."""
    ang = 2 * np.pi * np.arange(n) / n
    zs = np.linspace(0.0, height, rings)
    v = np.array([[x0 + radius * np.cos(a), radius * np.sin(a), z] for z in zs for a in ang])
    f = []
    for i in range(rings - 1):
        for k in range(n):
            a, b = i * n + k, i * n + (k + 1) % n
            c, d = a + n, b + n
            f += [(a, b, d), (a, d, c)]
    return v, np.array(f)


def _polygon(n, r):
    return 2 * n * r * np.sin(np.pi / n)


# ------------------------------------------------------------------------------------------------ geometry
@pytest.mark.parametrize("z", [0.13, 0.5, 0.87])
def test_cylinder_girth(z):
    v, f = _cylinder()
    e = G.mesh_edges(f)
    sec = G.plane_section(v, e, np.array([0.0, 0.0, 1.0]), z)
    length, hull, grad = G.hull_perimeter(sec.points[:, :2])
    assert len(sec) == 2 * 24  # every ring edge and diagonal between two rings is cut once
    assert length == pytest.approx(_polygon(24, 0.2), abs=1e-12)
    assert hull.size >= 24  # the diagonals' cut points lie on the polygon's sides (kept or not)
    # the gradient is the perimeter's derivative: scaling all points by (1 + h) scales it by (1 + h)
    q = sec.points[:, :2]
    assert float((grad * q[hull]).sum()) == pytest.approx(length, rel=1e-9)


def test_tilted_plane_and_components():
    v1, f1 = _cylinder(0.1, x0=-0.3)
    v2, f2 = _cylinder(0.15, x0=0.3)
    v = np.concatenate([v1, v2])
    f = np.concatenate([f1, f2 + v1.shape[0]])
    e = G.mesh_edges(f)
    ef = G.edge_faces(f, e)
    sec = G.plane_section(v, e, np.array([0.0, 0.0, 1.0]), 0.4)
    labels = G.section_components(sec.index, ef)
    assert np.unique(labels).size == 2
    q = sec.points[:, :2]
    left = labels == labels[np.argmin(q[:, 0])]
    assert G.hull_contains(q[left], np.array([-0.3, 0.0]))
    assert not G.hull_contains(q[left], np.array([0.3, 0.0]))
    assert G.hull_perimeter(q[left])[0] == pytest.approx(_polygon(24, 0.1), abs=1e-12)
    # a plane tilted by 30 degrees cuts an ellipse of semi-axes r and r / cos(30)
    n = np.array([np.sin(np.pi / 6), 0.0, np.cos(np.pi / 6)])
    v3, f3 = _cylinder(0.2, n=256, rings=3)
    sec = G.plane_section(v3, G.mesh_edges(f3), n, 0.5 * np.cos(np.pi / 6))
    length = G.hull_perimeter(sec.points @ G.plane_basis(n).T)[0]
    a, b = 0.2 / np.cos(np.pi / 6), 0.2
    ramanujan = np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b)))
    assert length == pytest.approx(ramanujan, rel=2e-4)


def test_convex_hull_drops_interior_and_collinear_points():
    pts = np.array([[0, 0], [1, 0], [2, 0], [2, 2], [0, 2], [1, 1], [0.5, 1.5]], dtype=float)
    hull = G.convex_hull(pts)
    assert sorted(hull.tolist()) == [0, 2, 3, 4]
    assert G.polygon_perimeter(pts[hull]) == pytest.approx(8.0)


# ------------------------------------------------------------------------------------------------ the table
def test_tube_girths_are_exact(model):
    """The test model's limbs and neck are frusta with 16-sided rings: a plane perpendicular to the
    tube axis cuts a regular 16-gon whose radius is the tube's at the measured fraction."""
    mm = Measurer(model)
    got = mm.measure(Params())
    plans = {p.spec.name: p for p in mm._girths if p.side in ("", "L")}
    for name, r0, r1 in (
        ("thigh", 0.08, 0.06),
        ("calf", 0.06, 0.045),
        ("upper_arm", 0.055, 0.045),
        ("neck", 0.06, 0.06),
    ):
        tau = plans[name].tau
        assert got.get(name) == pytest.approx(_polygon(16, r0 + tau * (r1 - r0)), abs=1e-7), name
    assert plans["upper_arm"].tau == pytest.approx(0.5)  # half way shoulder -> elbow (MUAC)
    assert plans["thigh"].tau == pytest.approx(0.2)  # the fullest level of a tapering thigh


def test_measurements_on_both_models(any_model):
    m = measure(any_model, Params())
    d = m.cm()
    want = {"height", "arm_span", "leg_length", "shoulder_width", "crotch_height", "inseam", "chest", "waist", "hip"}
    assert want <= set(d)
    assert set(d) <= set(MEASUREMENT_NAMES)
    # plausible orders
    assert d["crotch_height"] < d["leg_length"] + 15 < d["height"]
    assert d["inseam"] > d["crotch_height"] - 1  # along the inside of the leg: at least the vertical drop
    assert 0.55 * d["hip"] < d["waist"] < 1.2 * d["hip"]
    # the height is the mesh's crown-to-sole extent (smooth max/min: within half a millimetre)
    v = any_model.forward(Params(), correctives=False).vertices
    parts = any_model.metadata.get("vertex_parts", {})
    body = v[: parts["body"][1]] if "body" in parts else v
    assert m.height == pytest.approx(float(body[:, 2].max() - body[:, 2].min()), abs=5e-4)


def test_default_body_figures():
    """Realistic values on the presets (the MakeHuman average bodies)."""
    from atlas_addon.core import load_model
    from atlas_addon.core.model import default_model_path

    if not default_model_path().is_file():
        pytest.skip("default body missing")
    body = load_model()
    f = measure(body, body.presets["average_female"]).cm()
    m = measure(body, body.presets["average_male"]).cm()
    assert f["height"] == pytest.approx(159.0, abs=0.5) and m["height"] == pytest.approx(173.0, abs=0.5)
    for d in (f, m):  # adult ranges
        assert 75 < d["chest"] < 110 and 55 < d["waist"] < 95 and 85 < d["hip"] < 115
        assert 45 < d["thigh"] < 70 and 28 < d["calf"] < 45 and 20 < d["upper_arm"] < 40 and 24 < d["neck"] < 45
        assert d["underbust"] < d["chest"] and d["waist"] < d["hip"]
    assert f["chest"] - f["underbust"] > m["chest"] - m["underbust"]  # the bust
    assert f["hip"] - f["waist"] > m["hip"] - m["waist"]


def test_independent_of_pose_expression_and_transform(any_model):
    p = any_model.sample_params(3)
    a = measure(any_model, p)
    q = p.resolved(any_model)
    q.pose[:] = 0.3
    q.expression[:] = 0.5
    q.global_translation[:] = (1.0, 2.0, 3.0)
    q.global_rotation[:] = (0.0, 0.0, 1.0)
    assert Measurer(any_model).measure(q) == a


def test_skeleton_measurements_ignore_the_surface(any_model):
    """Arm span and shoulder width are joint distances: the surface shape cannot move them (the
    decoupling); girths change with the shape."""
    a = measure(any_model, Params(skeleton=[1.0]))
    b = measure(any_model, Params(skeleton=[1.0], shape=[2.0, -1.5, 1.0]))
    assert b.arm_span == a.arm_span and b.shoulder_width == a.shoulder_width
    assert any(abs(b.get(n) - a.get(n)) > 1e-3 for n in ("chest", "waist", "hip", "thigh"))


def test_monotonic_in_size(model):
    a = measure(model, Params(skeleton=[-1.0]))
    b = measure(model, Params(skeleton=[1.0]))
    assert b.height > a.height and b.arm_span > a.arm_span and b.leg_length > a.leg_length
    assert b.inseam > a.inseam and b.crotch_height > a.crotch_height


def test_uniform_scale_scales_everything(any_model):
    """Scaling the whole body by s (the body scale attribute) multiplies every length and girth by s."""
    attrs = np.zeros(any_model.num_attributes)
    attrs[any_model.attribute_index("scale_body")] = np.log2(1.1)
    base = measure(any_model, Params()).to_dict()
    big = measure(any_model, Params(skeletal_attributes=attrs)).to_dict()
    for n, v in base.items():
        assert big[n] == pytest.approx(1.1 * v, rel=2e-3, abs=5e-4), n


def test_mirror_symmetric(any_model):
    if any_model.mirror() is None:
        pytest.skip("no mirror block")
    q = Params.zeros(any_model)  # latents may have no mirror symmetry (test model): attributes only
    q.skeletal_attributes[:] = np.random.default_rng(0).normal(0.0, 0.03, any_model.num_attributes)
    a = measure(any_model, q).to_dict()
    b = measure(any_model, mirror_params(any_model, q)).to_dict()
    for n in a:
        assert b[n] == pytest.approx(a[n], abs=1e-6), n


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


def test_jacobian_matches_finite_differences(any_model):
    mm = measurer_for(any_model)
    K, A, S = any_model.num_skeleton, any_model.num_attributes, any_model.num_shape
    p = any_model.sample_params(7).resolved(any_model)
    z0 = np.concatenate([p.skeleton, np.zeros(A), p.shape])
    rng = np.random.default_rng(1)
    cols = np.unique(
        np.concatenate([np.arange(min(K, 4)), K + rng.choice(A, 8, replace=False), K + A + np.arange(min(S, 4))])
    )

    def ev(z, jac=False):
        return mm.evaluate(Params(skeleton=z[:K], skeletal_attributes=z[K : K + A], shape=z[K + A :]), jacobian=jac)

    jac = ev(z0, True).jacobian
    h = 1e-5
    for c in cols:
        d = np.zeros_like(z0)
        d[c] = h
        fd = (ev(z0 + d).values - ev(z0 - d).values) / (2 * h)
        assert np.abs(jac[:, c] - fd).max() < 1e-4 + 1e-3 * np.abs(fd).max(), c


def test_cache(model):
    mm = Measurer(model)
    a = mm.measure(Params(skeleton=[0.3]))
    assert mm.measure(Params(skeleton=[0.3])) is a
    assert mm.measure(Params(skeleton=[0.31])) is not a
    assert mm.measure(Params(skeleton=[0.3], shape=[0.1])) is not a  # the surface is part of the key
    for k in range(Measurer.CACHE_SIZE + 5):
        mm.measure(Params(skeleton=[k * 0.01]))
    assert len(mm._cache) == Measurer.CACHE_SIZE
    d = a.cm()
    assert d["height"] == pytest.approx(100 * a.height)


def test_loops_for_drawing(model):
    loops = Measurer(model).loops(Params())
    names = {(lp.name, lp.side) for lp in loops}
    assert ("waist", "") in names and ("thigh", "L") in names and ("thigh", "R") in names
    for lp in loops:
        assert lp.tape.shape[1] == 3 and lp.tape.shape[0] >= 3
        assert G.polygon_perimeter(lp.tape) == pytest.approx(lp.length, rel=1e-6)


# ------------------------------------------------------------------------------------------------ solver
def test_parse_targets():
    assert parse_targets("height=180, waist=78") == {"height": pytest.approx(1.8), "waist": pytest.approx(0.78)}
    assert parse_targets("Upper-Arm=30;") == {"upper_arm": pytest.approx(0.3)}
    for bad in ("height", "heigth=180", "waist=abc"):
        with pytest.raises(ParamsError):
            parse_targets(bad)


def test_solver_rejects_bad_targets(model):
    with pytest.raises(ParamsError):
        solve_measurements(model, Params(), {"wingspan": 1.0})
    with pytest.raises(ParamsError):
        solve_measurements(model, Params(), {"height": float("nan")})
    with pytest.raises(ParamsError):
        solve_measurements(model, Params(), {"underbust": 0.8})  # the test model cannot measure it


def _reachable_sample(model, seed):
    """A prior sample inside the ±3σ box (its measurements are reachable by construction)."""
    for k in range(50):
        p = model.sample_params(seed * 100 + k)
        if np.abs(p.skeleton).max() < 2.8 and np.abs(p.shape).max() < 2.8:
            return p
    raise AssertionError("no sample inside the box")


def test_solver_meets_random_targets(any_model):
    """Targets drawn from sampled bodies (random subsets of all measurements), starting from another
    sampled body: every target within 0.5 cm, every latent inside ±3σ. (The 4-component test model
    can only meet a few girths through its shape; the default body meets all 14 at once.)"""
    rng = np.random.default_rng(11)
    names = list(measure(any_model, Params()).to_dict())
    small = any_model.num_shape < 10
    for trial in range(3):
        goal = measure(any_model, _reachable_sample(any_model, 1 + trial)).to_dict()
        size = int(rng.integers(2, 4)) if small else int(rng.integers(2, len(names) + 1))
        pick = list(rng.choice(names, size=size, replace=False))
        if trial == 0 and not small:
            pick = names  # everything at once
        start = _reachable_sample(any_model, 7 + trial)
        rep = solve_measurements(any_model, start, {n: goal[n] for n in pick})
        assert rep.all_reached, rep.lines()
        for t in rep.targets.values():
            assert abs(t.shortfall) <= 0.005
        assert np.abs(rep.params.skeleton).max() <= 3.0 + 1e-9
        assert np.abs(rep.params.shape).max() <= 3.0 + 1e-9
        after = measure(any_model, rep.params)
        assert all(after.get(n) == pytest.approx(rep.targets[n].achieved) for n in pick)


def test_solver_uses_the_decoupling(any_model):
    """Length targets move the skeleton only when nothing else is asked; girth targets the shape only."""
    start = any_model.presets[any_model.preset_names[0]].resolved(any_model)
    m0 = measure(any_model, start)
    rep = solve_measurements(any_model, start, {"waist": m0.waist + 0.04})
    assert rep.all_reached
    assert np.array_equal(rep.params.skeleton, start.skeleton)
    assert np.array_equal(rep.params.skeletal_attributes, start.skeletal_attributes)
    assert not np.array_equal(rep.params.shape, start.shape)
    rep = solve_measurements(any_model, start, {"height": m0.height + 0.05})
    assert rep.all_reached and np.array_equal(rep.params.shape, start.shape)
    assert rep.after.arm_span > m0.arm_span  # a taller body keeps its proportions (not held)


def test_solver_holds_untargeted(default_body):
    """On the default body (the test model's 4 shape components cannot hold 7 girths)."""
    any_model = default_body
    start = any_model.presets[any_model.preset_names[0]].resolved(any_model)
    m0 = measure(any_model, start)
    rep = solve_measurements(any_model, start, {"waist": m0.waist - 0.04}, hold="girths")
    assert rep.all_reached
    assert rep.after.hip == pytest.approx(m0.hip, abs=3e-3) and rep.after.chest == pytest.approx(m0.chest, abs=3e-3)


def test_solver_out_of_reach(any_model):
    start = Params()
    rep = solve_measurements(any_model, start, {"height": 3.0, "waist": 0.2})
    assert not rep.all_reached
    short = {t.name: t.shortfall for t in rep.unreached}
    assert short["height"] < -0.5 and short["waist"] > 0.05  # as close as the prior allows, then reported
    _lo, hi = rep.targets["height"].range
    assert rep.targets["height"].limit == pytest.approx(hi) and rep.after.height == pytest.approx(hi, abs=0.005)
    assert np.abs(rep.params.skeleton).max() <= 3.0 + 1e-9 and np.abs(rep.params.shape).max() <= 3.0 + 1e-9
    assert "out of reach" in rep.message() and any("outside the prior" in line for line in rep.lines())
    # the best it can do: the tallest body the box allows
    taller = solve_measurements(any_model, start, {"height": 2.5})
    assert taller.after.height == pytest.approx(rep.after.height, abs=0.02)


def test_solver_keeps_pose_and_expression(model):
    p = model.sample_params(2).resolved(model)
    p.pose[:] = 0.1
    p.expression[:] = 0.4
    rep = solve_measurements(model, p, {"height": measure(model, p).height + 0.03})
    assert np.array_equal(rep.params.pose, p.pose) and np.array_equal(rep.params.expression, p.expression)
