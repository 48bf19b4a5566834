"""Every malformed model file raises the documented typed error, naming the key. Never crash, never unpickle."""

import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from atlas_addon.core import errors as E
from atlas_addon.core import load_model
from atlas_addon.core import model_format as fmt
from atlas_addon.core.testing import make_test_model

DOCS = Path(__file__).resolve().parents[2] / "docs" / "model_format.md"


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    model = make_test_model(ring=8, rings_per_tube=3)
    return dict(model.arrays), dict(model.metadata)


def write_raw(path, arrays, meta=None):
    """Write members without validation (to produce broken files)."""
    with zipfile.ZipFile(path, "w") as zf:
        for key, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=True)
            zf.writestr(key + ".npy", buf.getvalue())
        if meta is not None:
            buf = io.BytesIO()
            np.lib.format.write_array(buf, fmt.metadata_array(meta))
            zf.writestr("metadata.npy", buf.getvalue())
    return path


def load_variant(tmp_path, good, change=None, meta_change=None, drop=()):
    arrays, meta = dict(good[0]), json.loads(json.dumps(good[1]))
    for k in drop:
        arrays.pop(k)
    if change:
        arrays.update(change(arrays))
    if meta_change:
        meta_change(meta)
    path = write_raw(tmp_path / "m.npz", arrays, meta)
    return load_model(path, cache=False)


def test_good_file_loads(tmp_path, good):
    m = load_variant(tmp_path, good)
    assert m.num_joints == 18


CASES = [
    # (id, error, key, change, meta_change, drop)
    ("missing core key", E.MissingKeyError, "skin_weights", None, None, ("skin_weights",)),
    ("missing key of a present block", E.MissingKeyError, "expression_deltas", None, None, ("expression_deltas",)),
    ("extra key", E.UnexpectedKeyError, "betas", lambda a: {"betas": np.zeros(3)}, None, ()),
    ("wrong ndim", E.ShapeMismatchError, "template", lambda a: {"template": a["template"][:, :2]}, None, ()),
    (
        "inconsistent V",
        E.ShapeMismatchError,
        "skin_weights",
        lambda a: {"skin_weights": a["skin_weights"][:-1]},
        None,
        (),
    ),
    (
        "too many influences",
        E.ShapeMismatchError,
        "skin_indices",
        lambda a: {
            "skin_indices": np.zeros((a["template"].shape[0], 9), np.int32),
            "skin_weights": np.full((a["template"].shape[0], 9), 1 / 9, np.float32),
        },
        None,
        (),
    ),
    ("float faces", E.DTypeMismatchError, "faces", lambda a: {"faces": a["faces"].astype(np.float32)}, None, ()),
    (
        "half template",
        E.DTypeMismatchError,
        "template",
        lambda a: {"template": a["template"].astype(np.float16)},
        None,
        (),
    ),
    (
        "NaN",
        E.NonFiniteError,
        "shape_basis",
        lambda a: {
            "shape_basis": np.where(
                np.arange(a["shape_basis"].size).reshape(a["shape_basis"].shape) == 5, np.nan, a["shape_basis"]
            ).astype(np.float32)
        },
        None,
        (),
    ),
    (
        "Inf",
        E.NonFiniteError,
        "joint_offsets",
        lambda a: {"joint_offsets": np.where(np.eye(a["joint_offsets"].shape[0], 3) > 0, np.inf, a["joint_offsets"])},
        None,
        (),
    ),
    (
        "parent after child",
        E.TopologyError,
        "joint_parents",
        lambda a: {"joint_parents": np.r_[a["joint_parents"][:3], [5], a["joint_parents"][4:]].astype(np.int32)},
        None,
        (),
    ),
    (
        "no root first",
        E.TopologyError,
        "joint_parents",
        lambda a: {"joint_parents": np.r_[[0], a["joint_parents"][1:]].astype(np.int32)},
        None,
        (),
    ),
    (
        "skin index out of range",
        E.IndexRangeError,
        "skin_indices",
        lambda a: {
            "skin_indices": np.where(
                np.arange(a["skin_indices"].size).reshape(a["skin_indices"].shape) == 7, 99, a["skin_indices"]
            ).astype(np.int32)
        },
        None,
        (),
    ),
    ("face index out of range", E.IndexRangeError, "faces", lambda a: {"faces": a["faces"] + 10**6}, None, ()),
    (
        "weights do not sum to 1",
        E.WeightSumError,
        "skin_weights",
        lambda a: {"skin_weights": (a["skin_weights"] * 0.9).astype(np.float32)},
        None,
        (),
    ),
    (
        "negative weight",
        E.WeightSumError,
        "skin_weights",
        lambda a: {
            "skin_weights": np.where(
                np.arange(a["skin_weights"].size).reshape(a["skin_weights"].shape) == 0, -0.5, a["skin_weights"]
            ).astype(np.float32)
        },
        None,
        (),
    ),
    (
        "corrective feature column out of range",
        E.IndexRangeError,
        "corrective_layer1_indices",
        lambda a: {"corrective_layer1_indices": a["corrective_layer1_indices"] * np.array([[1], [100]], np.int32)},
        None,
        (),
    ),
    (
        "corrective vertex out of range",
        E.IndexRangeError,
        "corrective_group_vertices",
        lambda a: {"corrective_group_vertices": a["corrective_group_vertices"] + 10**6},
        None,
        (),
    ),
    (
        "corrective weights length",
        E.ShapeMismatchError,
        "corrective_group_weights",
        lambda a: {"corrective_group_weights": a["corrective_group_weights"][:-3]},
        None,
        (),
    ),
    (
        "expression offsets",
        E.IndexRangeError,
        "expression_offsets",
        lambda a: {"expression_offsets": a["expression_offsets"][::-1].copy()},
        None,
        (),
    ),
    (
        "keypoint column out of range",
        E.IndexRangeError,
        "keypoint_indices",
        lambda a: {"keypoint_indices": a["keypoint_indices"] * np.array([[1], [1000]], np.int32)},
        None,
        (),
    ),
    (
        "mirror not an involution",
        E.IndexRangeError,
        "joint_mirror",
        lambda a: {"joint_mirror": np.zeros_like(a["joint_mirror"])},
        None,
        (),
    ),
    (
        "polygon corners",
        E.ShapeMismatchError,
        "polygon_vertices",
        lambda a: {"polygon_vertices": a["polygon_vertices"][:-1], "polygon_uvs": a["polygon_uvs"][:-1]},
        None,
        (),
    ),
    (
        "unnormalised quaternion",
        E.ShapeMismatchError,
        "joint_prerotations",
        lambda a: {"joint_prerotations": a["joint_prerotations"] * 2},
        None,
        (),
    ),
    (
        "prior size",
        E.ShapeMismatchError,
        "prior_mean",
        lambda a: {"prior_mean": np.zeros(2), "prior_covariance": np.eye(2)},
        None,
        (),
    ),
    ("names count", E.MetadataError, "metadata.joint_names", None, lambda m: m["joint_names"].pop(), ()),
    ("wrong units", E.MetadataError, "metadata.units", None, lambda m: m.update(units="cm"), ()),
    ("wrong axes", E.MetadataError, "metadata.axes", None, lambda m: m.update(axes={"up": "+Y", "forward": "+Z"}), ()),
    ("wrong format name", E.MetadataError, "metadata.format", None, lambda m: m.update(format="smplx"), ()),
    ("future version", E.MetadataError, "metadata.format_version", None, lambda m: m.update(format_version=99), ()),
    (
        "bad attribute kind",
        E.MetadataError,
        "metadata.attribute_kinds",
        None,
        lambda m: m["attribute_kinds"].__setitem__(0, "length"),
        (),
    ),
    (
        "lod weights",
        E.WeightSumError,
        "lod_half_weights",
        lambda a: {"lod_half_weights": a["lod_half_weights"] * 2},
        None,
        (),
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_malformed_variants_raise_the_documented_error(tmp_path, good, case):
    _, err, key, change, meta_change, drop = case
    with pytest.raises(err) as info:
        load_variant(tmp_path, good, change, meta_change, drop)
    assert info.value.key == key
    assert key in str(info.value)
    assert isinstance(info.value, E.ModelFormatError)


def test_not_a_zip(tmp_path):
    p = tmp_path / "model.npz"
    p.write_text("this is not a model")
    with pytest.raises(E.NotAZipError):
        load_model(p, cache=False)
    with pytest.raises(E.NotAZipError):  # a bare .npy is not an npz either
        np.save(tmp_path / "x.npy", np.zeros(3))
        load_model(tmp_path / "x.npy", cache=False)


def test_missing_file(tmp_path):
    with pytest.raises(E.ModelFormatError, match="no such file"):
        load_model(tmp_path / "absent.npz", cache=False)


def test_pickled_object_array_is_refused_without_unpickling(tmp_path, good):
    class Boom:
        def __reduce__(self):
            return (exec, ("import pathlib; pathlib.Path({!r}).write_text('pwned')".format(str(tmp_path / "pwned")),))

    arrays = dict(good[0])
    arrays["template"] = np.array([Boom()], dtype=object)
    path = write_raw(tmp_path / "evil.npz", arrays, good[1])
    with pytest.raises(E.PickledDataError) as info:
        load_model(path, cache=False)
    assert info.value.key == "template"
    assert not (tmp_path / "pwned").exists()


def test_missing_and_broken_metadata(tmp_path, good):
    path = write_raw(tmp_path / "nometa.npz", good[0], None)
    with pytest.raises(E.MissingKeyError) as info:
        load_model(path, cache=False)
    assert info.value.key == "metadata"
    arrays = dict(good[0])
    arrays["metadata"] = np.array("{not json")
    path = write_raw(tmp_path / "badjson.npz", arrays, None)
    with pytest.raises(E.MetadataError):
        load_model(path, cache=False)
    arrays["metadata"] = np.zeros(3)
    path = write_raw(tmp_path / "numeta.npz", arrays, None)
    with pytest.raises(E.DTypeMismatchError):
        load_model(path, cache=False)


def test_non_npy_member_is_refused(tmp_path, good):
    path = write_raw(tmp_path / "extra.npz", good[0], good[1])
    with zipfile.ZipFile(path, "a") as zf:
        zf.writestr("readme.txt", "hello")
    with pytest.raises(E.UnexpectedKeyError):
        load_model(path, cache=False)


def test_random_corruption_never_crashes(tmp_path, good):
    """Truncated or bit-flipped files raise ModelFormatError (or load), never anything else."""
    model = make_test_model(ring=8, rings_per_tube=3)
    src = tmp_path / "src.npz"
    model.save(src, compress=False)
    data = bytearray(src.read_bytes())
    rng = np.random.default_rng(0)
    outcomes = {"error": 0, "loaded": 0}
    for i in range(60):
        buf = bytearray(data)
        if i % 3 == 0:
            buf = buf[: int(rng.integers(10, len(buf)))]
        else:
            for pos in rng.integers(0, len(buf), 8):
                buf[pos] ^= 0xFF
        p = tmp_path / f"c{i}.npz"
        p.write_bytes(bytes(buf))
        try:
            load_model(p, cache=False)
            outcomes["loaded"] += 1
        except E.ModelFormatError:
            outcomes["error"] += 1
    assert outcomes["error"] > 0


def test_every_key_is_documented():
    text = DOCS.read_text()
    for spec in fmt.KEYS:
        assert f"`{spec.name}`" in text, f"{spec.name} is not documented in docs/model_format.md"
    for templ in ("hand_pca_<side>_joints", "lod_<name>_faces"):
        assert templ in text
    documented_errors = set(re.findall(r"`(\w+Error)`", text))
    for name in (
        "NotAZipError",
        "PickledDataError",
        "MissingKeyError",
        "UnexpectedKeyError",
        "ShapeMismatchError",
        "DTypeMismatchError",
        "NonFiniteError",
        "TopologyError",
        "IndexRangeError",
        "WeightSumError",
        "MetadataError",
    ):
        assert name in documented_errors
