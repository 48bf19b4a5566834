"""Driver plan (bpy-free): one simple-expression driver per shape/expression key, reading the Key's
parameter mirror (the skeleton is not driven: tests/unit/test_identity.py)."""

import math

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import driverplan as dp
from atlas_addon.core import identity as ident
from atlas_addon.core import rigplan as rp
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


@pytest.fixture(scope="module")
def plan(model):
    return dp.plan_drivers(model)


def _random_params(model, rng) -> Params:
    return Params(
        shape=rng.normal(0, 1.5, model.num_shape),
        expression=rng.uniform(0, 1, model.num_expression),
        skeleton=rng.normal(0, 1.5, model.num_skeleton),
        skeletal_attributes=rng.normal(0, 0.15, model.num_attributes),
        pose=rng.normal(0, 0.4, (model.num_joints, 3)),
        global_rotation=rng.normal(0, 0.5, 3),
        global_translation=rng.normal(0, 1, 3),
    )


def test_every_expression_is_simple_and_fits(plan):
    assert plan.drivers
    for d in plan.drivers:
        assert dp.is_simple_subset(d.expression), d.expression
        assert len(d.expression) <= dp.MAX_EXPRESSION_LENGTH
        assert len({v.name for v in d.variables}) == len(d.variables)
        for v in d.variables:
            assert v.name not in dp.SIMPLE_FUNCTIONS and v.name.isidentifier()


def test_shape_key_drivers_read_the_keys_mirror(model, plan):
    """One driver per shape/expression key, value = its parameter's entry in the Key's mirror: a
    driver on the Key that reads the Key is not re-run by pose changes (core/identity.py)."""
    keys = plan.of_kind("shape") + plan.of_kind("expression")
    assert len(keys) == len(plan.drivers) == model.num_shape + model.num_expression
    mesh = rp.plan_mesh(model)
    for d in keys:
        assert d.owner == "KEY" and d.expression == "a" and len(d.variables) == 1
        (v,) = d.variables
        assert v.source == "KEY_DATA"
        i = int(v.data_path.split("[")[2].split("]")[0])
        assert v.data_path == ident.mirror_path(d.kind, i)
        assert d.data_path == f'key_blocks["{mesh.key(d.kind, i).name}"].value'
    assert plan.array_properties == (
        (ident.MIRROR_PROPERTIES["shape"], model.num_shape),
        (ident.MIRROR_PROPERTIES["expression"], model.num_expression),
    )
    assert not any("pose.bones" in d.data_path for d in plan.drivers)  # bones are not driven


@pytest.mark.parametrize("seed", range(3))
def test_plan_evaluates_to_the_parameters(model, plan, seed):
    rng = np.random.default_rng(seed)
    p = _random_params(model, rng).resolved(model)
    values = {}
    for g, vec in (("shape", p.shape), ("expression", p.expression)):
        for i, x in enumerate(vec):
            values[ident.mirror_path(g, i)] = float(x)
    for use_expressions in (False, True):
        out = dp.evaluate_plan(plan, values, use_expressions=use_expressions)
        mesh = rp.plan_mesh(model)
        for k in mesh.shape_keys:
            if k.kind in ("shape", "expression"):
                want = (p.shape if k.kind == "shape" else p.expression)[k.index]
                assert out[("KEY", f'key_blocks["{k.name}"].value', -1)] == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize(
    "expr,ok",
    [
        ("a", True),
        ("-.5*a+1e-5*b", True),
        ("exp(.69*a)", True),
        ("a**2", False),
        ("a.real", False),
        ("__import__('os')", False),
        ("x" * 300, False),
        ("max(a, 0.2) * 3", True),
        ("'s'", False),
    ],
)
def test_simple_subset_checker(expr, ok):
    assert dp.is_simple_subset(expr) is ok


def test_format_linear_and_evaluate():
    e = dp.format_linear(0.25, [(1.0, "a"), (-1.0, "b"), (-0.000012345678, "c"), (3.0, "d")])
    assert e == ".25+a-b-1.2345678e-5*c+3*d"
    v = dp.evaluate_expression(e, {"a": 1, "b": 2, "c": 1e5, "d": 0.5})
    assert v == pytest.approx(0.25 + 1 - 2 - 1.2345678 + 1.5)
    assert dp.evaluate_expression(
        dp.format_linear(0.0, [(math.log(2), "a")], function="exp"), {"a": 1}
    ) == pytest.approx(2.0, rel=1e-8)
    assert dp.format_linear(0.0, []) == "0"
    names = dp.variable_names(60)
    assert len(set(names)) == 60 and names[:3] == ["a", "b", "c"] and names[26] == "a0"


# ---------------------------------------------------------------------- on every model (default body too)
def test_plan_on_every_model(any_model):
    m = any_model
    plan = dp.plan_drivers(m)
    assert all(dp.is_simple_subset(d.expression) for d in plan.drivers)
    assert len(plan.of_kind("shape")) == m.num_shape and len(plan.of_kind("expression")) == m.num_expression
