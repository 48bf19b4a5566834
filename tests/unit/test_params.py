"""Every entry into Params checks its values (issue 8 item 4), and Model.forward is finite in the documented ranges.

Before: ``Params(pose=[[nan, 0, 0]])`` was accepted and made every vertex NaN; ``Params(shape="abc")``, ragged
lists, complex numbers and ``forward(dict)`` raised raw ValueError/TypeError/AttributeError. Now every field,
through every entry (constructor, from_dict, coerce, resolved after a reassignment or an in-place edit), raises
ParamsError naming the field.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from atlas_addon.core import Params, ParamsError
from atlas_addon.core import ranges as rp
from atlas_addon.core.params import RANGES

FIELDS = ("shape", "expression", "skeleton", "skeletal_attributes", "pose", "global_rotation", "global_translation")
NAN, INF = float("nan"), float("inf")


def _good(name):
    return [[0.1, 0.2, 0.3]] if name == "pose" else [0.1, 0.2, 0.3]


BAD_VALUES = {
    "string": "abc",
    "numeric string": "1.0",
    "bytes": b"\x00\x01",
    "mixed string": [1.0, "a", 2.0],
    "ragged": [[1.0, 2.0, 3.0], [1.0]],
    "complex scalar": 1 + 2j,
    "complex list": [1.0, 2j, 0.0],
    "complex array": np.array([1.0, 0.0, 0.0], dtype=np.complex128),
    "dict": {"a": 1.0},
    "set": {1.0, 2.0},
    "None inside": [1.0, None, 0.0],
    "object": object(),
    "bool": True,
    "bool list": [True, False, True],
    "bool mixed": [0.5, True, 0.0],
    "bool array": np.array([True, False, True]),
    "nan": [0.0, NAN, 0.0],
    "inf": [INF, 0.0, 0.0],
    "-inf": [0.0, 0.0, -INF],
    "numpy nan": np.array([0.0, 0.0, np.nan], dtype=np.float32),
    "huge int": [10**400, 0, 0],
    "datetime": np.array(["2020-01-01"] * 3, dtype="datetime64[D]"),
}


@pytest.mark.parametrize("name", FIELDS)
@pytest.mark.parametrize("kind", sorted(BAD_VALUES))
def test_constructor_rejects_malformed_values_naming_the_field(name, kind):
    value = BAD_VALUES[kind]
    if name == "pose" and isinstance(value, list) and value and not isinstance(value[0], list):
        value = [value]  # one joint: the same bad entries in a (1, 3) pose
    with pytest.raises(ParamsError) as err:
        Params(**{name: value})
    assert err.value.field == name and name in str(err.value)
    with pytest.raises(ParamsError) as err:  # the same through from_dict (JSON / to_dict input)
        Params.from_dict({name: value})
    assert err.value.field == name


@pytest.mark.parametrize("name", FIELDS)
def test_non_finite_entry_is_located(name):
    value = np.zeros((2, 3)) if name == "pose" else np.zeros(3)
    value[(1, 2) if name == "pose" else 2] = NAN
    with pytest.raises(ParamsError, match=rf"{name}\[{'1, 2' if name == 'pose' else '2'}\] is nan"):
        Params(**{name: value})


@pytest.mark.parametrize(
    "value",
    [
        [1, 2, 3],
        (0.5, -1, 2),
        np.array([1, 2, 3], dtype=np.int32),
        np.array([1, 2, 3], dtype=np.uint8),
        np.array([0.1, 0.2, 0.3], dtype=np.float32),
        [np.float32(0.1), np.int64(2), 3],
        range(3),
    ],
    ids=["ints", "tuple", "int32", "uint8", "float32", "numpy scalars", "range"],
)
def test_numbers_of_any_numeric_type_are_accepted(value):
    for name in FIELDS:
        v = [list(value)] if name == "pose" else value
        p = Params(**{name: v})
        got = getattr(p, name)
        assert got.dtype == np.float64 and np.allclose(got.reshape(-1), np.asarray(list(value), dtype=np.float64))


def test_values_are_copied_not_aliased():
    src = np.zeros(4)
    p = Params(shape=src)
    src[0] = NAN  # the caller's array changing later never reaches the Params
    assert p.shape[0] == 0.0


def test_shapes():
    assert Params(shape=1.5).shape.tolist() == [1.5]  # a scalar is a one-entry vector
    assert Params(pose=np.zeros(6)).pose.shape == (2, 3)  # flat (3J,) pose
    assert Params(global_rotation=[]).global_rotation.tolist() == [0.0, 0.0, 0.0]
    for bad in ({"shape": np.zeros((2, 2))}, {"pose": np.zeros((2, 2))}, {"pose": np.zeros(4)}, {"pose": 1.0}):
        with pytest.raises(ParamsError):
            Params(**bad)
    with pytest.raises(ParamsError, match="global_translation must have 3 entries"):
        Params(global_translation=[1.0, 2.0])


def test_resolved_checks_again_after_reassignment_or_in_place_edits(any_model):
    p = Params(shape=[1.0], pose=np.zeros((any_model.num_joints, 3)))
    p.pose[0, 2] = INF  # in place, after construction
    with pytest.raises(ParamsError, match=r"pose\[0, 2\] is inf") as err:
        p.resolved(any_model)
    assert err.value.field == "pose"
    for name in FIELDS:
        q = Params()
        setattr(q, name, "abc")
        with pytest.raises(ParamsError) as err:
            q.resolved(any_model)
        assert err.value.field == name
    with pytest.raises(ParamsError) as err:
        Params(skeleton=np.zeros(any_model.num_skeleton + 1)).resolved(any_model)
    assert err.value.field == "skeleton"


def test_coerce_and_from_dict_entries(any_model):
    p = Params(shape=[0.5], pose=[[0.1, 0.0, 0.0]])
    assert Params.coerce(p) is p
    assert Params.coerce(p.to_dict()).allclose(p)
    assert Params.coerce(None, allow_none=True).allclose(Params())
    for bad in (None, "shape=1", [1.0, 2.0], 3.0, np.zeros(3)):
        with pytest.raises(ParamsError, match="expected Params or a dict"):
            Params.coerce(bad)
    for bad in (None, [("shape", [1.0])], "abc"):
        with pytest.raises(ParamsError, match="expected a dict"):
            Params.from_dict(bad)
    with pytest.raises(ParamsError, match="unknown parameter field"):
        Params.from_dict({"betas": [1.0]})
    with pytest.raises(ParamsError, match="unknown parameter field"):
        Params.from_dict({1: [1.0]})
    with pytest.raises(ParamsError):
        p.allclose("abc")


def test_forward_accepts_params_or_dict_and_nothing_else(any_model):
    p = Params(shape=[0.5], skeleton=[0.3], pose=[[0.2, 0.0, 0.1]])
    a = any_model.forward(p).vertices
    assert np.array_equal(any_model.forward(p.to_dict()).vertices, a)
    assert np.array_equal(any_model.forward({"shape": [0.5], "skeleton": [0.3], "pose": [[0.2, 0, 0.1]]}).vertices, a)
    assert np.array_equal(any_model.forward().vertices, any_model.forward({}).vertices)
    for bad in ("abc", [0.5], 1.0, {"pose": [[NAN, 0.0, 0.0]]}, {"betas": [1.0]}):
        with pytest.raises(ParamsError):
            any_model.forward(bad)
    for method in (any_model.skeleton, any_model.rest_surface, any_model.skeletal_attributes):
        assert method({"skeleton": [0.3]}) is not None
        with pytest.raises(ParamsError):
            method("abc")


def test_documented_ranges_are_the_blender_property_limits():
    assert RANGES["shape"] == rp.SHAPE_RANGE
    assert RANGES["expression"] == rp.EXPRESSION_RANGE
    assert RANGES["skeleton"] == rp.LATENT_RANGE
    assert RANGES["skeletal_attributes"] == rp.ATTRIBUTE_RANGE
    assert set(RANGES) == set(FIELDS)


def _extremes(model):
    """All limits of the documented ranges at once, in every sign combination, and random values inside."""
    n = {"shape": model.num_shape, "expression": model.num_expression, "skeleton": model.num_skeleton}
    n["skeletal_attributes"] = model.num_attributes
    for signs in itertools.product((0, 1), repeat=4):
        yield Params(
            **{k: np.full(n[k], RANGES[k][s]) for k, s in zip(n, signs)},
            pose=np.full((model.num_joints, 3), 100.0 if signs[0] else -100.0),  # large rotations (radians)
            global_rotation=[1e3, -1e3, 1e3],
            global_translation=[RANGES["global_translation"][signs[1]]] * 3,
        )
    rng = np.random.default_rng(8)
    for _ in range(12):
        yield Params(
            shape=rng.normal(0, 5, n["shape"]),  # +-5 sigma latents, and beyond
            expression=rng.uniform(*RANGES["expression"], n["expression"]),
            skeleton=rng.choice([-1.0, 1.0], n["skeleton"]) * rng.uniform(5, 20, n["skeleton"]),
            skeletal_attributes=rng.choice(RANGES["skeletal_attributes"], n["skeletal_attributes"]),
            pose=rng.normal(0, math.pi, (model.num_joints, 3)),
            global_rotation=rng.normal(0, 10, 3),
            global_translation=rng.uniform(-1e3, 1e3, 3),
        )


def test_forward_is_finite_at_the_limits_of_the_documented_ranges(any_model):
    for p in _extremes(any_model):
        for correctives in (True, False):
            out = any_model.forward(p, correctives=correctives)
            assert np.isfinite(out.vertices).all() and np.isfinite(out.joint_matrices).all()
            assert out.keypoints is None or np.isfinite(out.keypoints).all()


@pytest.mark.parametrize(
    "name, value",
    [("skeletal_attributes", 1e4), ("skeleton", 1e5), ("global_translation", 1e39), ("shape", 1e300)],
)
def test_finite_values_far_outside_the_ranges_raise_instead_of_a_nan_body(any_model, name, value):
    n = {"skeletal_attributes": any_model.num_attributes, "skeleton": any_model.num_skeleton}
    n.update(shape=any_model.num_shape, global_translation=3)
    with np.errstate(all="ignore"), pytest.raises(ParamsError, match="non-finite body") as err:
        any_model.forward(Params(**{name: np.full(n[name], value)}))
    assert err.value.field == name
