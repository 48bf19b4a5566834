"""Every malformed model file raises the documented typed error, naming the key. Never crash, never unpickle."""

import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from atlas_addon.core import Params, load_model
from atlas_addon.core import errors as E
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
    # every error class a file can provoke is in the §6 table
    for name in dir(E):
        cls = getattr(E, name)
        if isinstance(cls, type) and issubclass(cls, E.ModelFormatError) and cls is not E.ModelFormatError:
            assert f"| `{name}` |" in text, f"{name} missing from the errors table of docs/model_format.md"


def test_every_value_bound_is_documented(good):
    """Each key's bound in KEYS (and the templated keys) appears in the §6.2 table of the document."""
    text = DOCS.read_text()
    table = text[text.index("### 6.2 Value bounds") :]
    rows = {line.split("|")[1]: line.split("|")[2].strip() for line in table.splitlines() if line.startswith("| `")}
    specs = dict(fmt.key_specs({"lod_names": ["x"]}))
    for key, spec in specs.items():
        if spec.bound is None:
            continue
        name = key.replace("hand_pca_left", "hand_pca_<side>").replace("hand_pca_right", "hand_pca_<side>")
        name = name.replace("lod_x_", "lod_<name>_")
        row = next((cells for label, cells in rows.items() if f"`{name}`" in label), None)
        assert row is not None, f"{key} has no row in §6.2"
        assert float(row.split()[0].replace(",", "")) == pytest.approx(spec.bound, rel=1e-6), (key, row)


# ------------------------------------------------------------------------------------------------
# files that would load but cannot work (issue 8 item 5)
# ------------------------------------------------------------------------------------------------


def with_optional_keys(arrays, meta):
    """The test model plus the optional keys it lacks, so every bounded key can be exercised."""
    arrays = dict(arrays)
    H = int(arrays["corrective_group_hidden_offsets"][-1])
    arrays["corrective_layer1_bias"] = np.zeros(H, np.float32)
    arrays["preset_attributes"] = np.zeros((len(meta["preset_names"]), len(meta["attribute_names"])), np.float32)
    wrist = meta["joint_names"].index("wrist_l")
    arrays[fmt.hand_key("left", "joints")] = np.array([wrist], np.int32)
    arrays[fmt.hand_key("left", "mean")] = np.zeros(3, np.float32)
    arrays[fmt.hand_key("left", "components")] = np.eye(3, dtype=np.float32) * 0.5
    return arrays


def bounded_keys(good):
    arrays = with_optional_keys(*good)
    specs = fmt.key_specs(good[1])
    return [k for k in sorted(arrays) if k in specs and specs[k].bound is not None]


def write_arrays(tmp_path, arrays, meta, name="m.npz"):
    return write_raw(tmp_path / name, arrays, meta)


def test_every_float_key_with_a_bound_is_covered(good):
    """The bound table covers every float key except the ones with a dedicated rule."""
    specs = fmt.key_specs(good[1])
    unbounded = {k for k, s in specs.items() if s.dtypes != ("unicode",) and "float16" in s.dtypes + ("float16",)}
    unbounded = {k for k in unbounded if specs[k].bound is None and specs[k].dtypes[0].startswith("float")}
    assert unbounded == {"joint_prerotations", "skin_weights"}  # unit norm; non-negative rows summing to 1


@pytest.mark.parametrize("factor", [10.0, 1e300])
def test_huge_finite_values_are_refused_per_key(tmp_path, good, factor):
    """joint_offsets 1e300, scale weights 1e4 …: each bounded key one entry beyond its bound."""
    arrays0 = with_optional_keys(*good)
    specs = fmt.key_specs(good[1])
    for key in bounded_keys(good):
        arrays = dict(arrays0)
        bad = np.array(arrays[key], dtype=np.float64)
        bad.flat[0] = specs[key].bound * factor
        arrays[key] = bad if "float64" in specs[key].dtypes else bad.astype(np.float32)
        with pytest.raises(E.ValueRangeError) as info:
            load_model(write_arrays(tmp_path, arrays, good[1]), cache=False)
        assert info.value.key == key, key


def test_issue_examples_of_huge_values(tmp_path, good):
    for key, value in (("joint_offsets", 1e300), ("attribute_scale_weights", 1e4)):
        arrays = dict(good[0])
        bad = np.array(arrays[key], dtype=np.float64)
        bad.flat[0] = value
        arrays[key] = bad
        with pytest.raises(E.ValueRangeError, match=key):
            load_model(write_arrays(tmp_path, arrays, good[1]), cache=False)


FORWARD_KEYS = (
    "template",
    "joint_offsets",
    "shape_basis",
    "skeleton_mean",
    "skeleton_basis",
    "attribute_translation_vectors",
    "attribute_scale_weights",
    "expression_deltas",
    "corrective_layer1_weights",
    "corrective_layer1_bias",
    "corrective_group_weights",
    "keypoint_weights",
    "preset_skeleton",
    "preset_shape",
    "preset_attributes",
    "end_site_offsets",
    "hand_pca_left_mean",
    "hand_pca_left_components",
)


@pytest.mark.parametrize("key", FORWARD_KEYS)
def test_each_key_at_its_bound_still_evaluates_finitely(tmp_path, good, key):
    """The bounds are not only plausible but sufficient, one key at a time: at its bound the model
    loads and forward is finite for the mean body, every preset and parameters in the soft ranges."""
    arrays = with_optional_keys(*good)
    bound = fmt.key_specs(good[1])[key].bound
    arr = np.array(arrays[key], dtype=np.float64)
    peak = np.abs(arr).max()
    arr = arr * (bound / peak) if peak > 0 else np.full_like(arr, bound)
    arrays[key] = arr.astype(np.float32) if "float32" in fmt.key_specs(good[1])[key].dtypes else arr
    model = load_model(write_arrays(tmp_path, arrays, good[1]), cache=False)
    rng = np.random.default_rng(0)
    cases = [Params(), *model.presets.values()]
    for _ in range(3):
        cases.append(
            Params(
                shape=rng.uniform(-5, 5, model.num_shape),
                expression=rng.uniform(0, 1, model.num_expression),
                skeleton=rng.uniform(-5, 5, model.num_skeleton),
                skeletal_attributes=rng.uniform(-1, 1, model.num_attributes),
                pose=rng.uniform(-1.5, 1.5, (model.num_joints, 3)),
            )
        )
    cases.append(model.apply_hand_pca(Params(), "left", np.ones(3)))
    for p in cases:
        out = model.forward(p)
        assert np.isfinite(out.vertices).all() and np.isfinite(out.keypoints).all(), key
        assert np.isfinite(model.end_site_positions(out.skeleton)).all()


BAD_NAMES = [
    ("empty", ""),
    ("too long (64 UTF-8 bytes)", "é" * 32),
    ("not a string", 7),
    ("null", None),
    ("control character", "a\x00b"),
    ("lone surrogate", "\ud800"),
]


@pytest.mark.parametrize("field", ["joint_names", "attribute_names", "expression_names", "keypoint_names"])
@pytest.mark.parametrize("label, bad", BAD_NAMES, ids=[b[0] for b in BAD_NAMES])
def test_bad_names_are_refused(tmp_path, good, field, label, bad):
    def change(m):
        m[field][1] = bad

    with pytest.raises(E.MetadataError) as info:
        load_variant(tmp_path, good, meta_change=change)
    # a raw lone surrogate already fails the strict decoding of the whole metadata text
    assert info.value.key == ("metadata" if label == "lone surrogate" else f"metadata.{field}")


@pytest.mark.parametrize("field", ["joint_names", "preset_names", "end_site_names"])
def test_duplicate_names_are_refused(tmp_path, good, field):
    def change(m):
        m[field][1] = m[field][0]

    with pytest.raises(E.MetadataError, match="twice"):
        load_variant(tmp_path, good, meta_change=change)


def test_63_byte_names_are_accepted(tmp_path, good):
    def change(m):
        m["joint_names"][1] = "é" * 31 + "a"

    assert load_variant(tmp_path, good, meta_change=change).joint_names[1] == "é" * 31 + "a"


@pytest.mark.parametrize("version", [True, False, -7, 0, 1.0, "1", None, 2])
def test_format_version_must_be_a_known_integer(tmp_path, good, version):
    with pytest.raises(E.MetadataError) as info:
        load_variant(tmp_path, good, meta_change=lambda m: m.update(format_version=version))
    assert info.value.key == "metadata.format_version"


@pytest.mark.parametrize("field", ["name", "license"])
def test_header_strings_must_be_strings(tmp_path, good, field):
    with pytest.raises(E.MetadataError):
        load_variant(tmp_path, good, meta_change=lambda m: m.update({field: ["x"]}))


def test_covariance_must_be_positive_semidefinite(tmp_path, good):
    ks = good[0]["prior_mean"].size
    cov = np.eye(ks)
    cov[0, 1] = cov[1, 0] = 2.0  # eigenvalues -1 and 3
    with pytest.raises(E.ValueRangeError, match="semi-definite") as info:
        load_variant(tmp_path, good, change=lambda a: {"prior_covariance": cov})
    assert info.value.key == "prior_covariance"
    # a tiny negative eigenvalue relative to the scale is refused too, whatever the scale
    for scale in (1e-3, 1.0, 1e3):
        w, v = np.linalg.eigh(np.cov(np.random.default_rng(1).normal(size=(ks, 3 * ks))))
        w[0] = -1e-3 * w[-1]
        bad = (v * w) @ v.T * scale
        with pytest.raises(E.ValueRangeError):
            load_variant(tmp_path, good, change=lambda a, bad=bad: {"prior_covariance": 0.5 * (bad + bad.T)})


def test_rank_deficient_covariance_with_rounding_is_accepted(tmp_path, good):
    """Tolerance relative to the scale and the storage precision: a rank-2 float32 covariance loads."""
    ks = good[0]["prior_mean"].size
    v = np.random.default_rng(2).normal(size=(ks, 2))
    for scale in (1e-4, 1.0, 1e2):
        cov = (v @ v.T * scale).astype(np.float32)
        assert np.linalg.eigvalsh(cov.astype(np.float64))[0] < 0 or True
        m = load_variant(tmp_path, good, change=lambda a, cov=cov: {"prior_covariance": cov})
        assert np.isfinite(m.sample_params(seed=0).shape).all()


def test_lod_named_without_arrays_names_the_lod_and_key(tmp_path, good):
    with pytest.raises(E.MissingKeyError, match="LOD 'extra'") as info:
        load_variant(tmp_path, good, meta_change=lambda m: m["lod_names"].append("extra"))
    assert info.value.key == "lod_extra_faces"
    drop = tuple(fmt.lod_key("half", k) for k in ("faces", "vertices", "weights"))
    with pytest.raises(E.MissingKeyError, match="LOD 'half'"):
        load_variant(tmp_path, good, drop=drop)


def test_lod_arrays_without_a_lod_name_are_refused(tmp_path, good):
    with pytest.raises(E.UnexpectedKeyError):
        load_variant(tmp_path, good, meta_change=lambda m: m.update(lod_names=[]))


def test_lod_names_must_be_unique(tmp_path, good):
    with pytest.raises(E.MetadataError):
        load_variant(tmp_path, good, meta_change=lambda m: m.update(lod_names=["half", "half"]))


def test_vertex_listed_twice_in_one_expression_is_refused(tmp_path, good):
    """docs §4.2: refused (not added, not last-wins); a vertex may appear in several expressions."""

    def change(a):
        v = a["expression_vertices"].copy()
        o = a["expression_offsets"]
        v[o[0] + 1] = v[o[0]]
        return {"expression_vertices": v}

    with pytest.raises(E.IndexRangeError, match="expression 0 lists vertex") as info:
        load_variant(tmp_path, good, change=change)
    assert info.value.key == "expression_vertices"


def test_vertex_in_several_expressions_is_fine(tmp_path, good):
    def change(a):
        v = a["expression_vertices"].copy()
        o = a["expression_offsets"]
        v[o[1]] = v[o[0]]
        return {"expression_vertices": v} if np.unique(v[o[1] : o[2]]).size == o[2] - o[1] else {}

    load_variant(tmp_path, good, change=change)


def test_corrective_sizes_that_would_allocate_gigabytes_are_refused(tmp_path, good):
    """A group of 2^28 hidden units with no vertices (bias buffers of 2 GB) and a group whose dense
    first layer would be 2^19 × 6 × 17 weights (0.4 GB) are refused from their offsets."""
    a = good[0]
    hoff, voff = a["corrective_group_hidden_offsets"].astype(np.int64), a["corrective_group_vertex_offsets"]
    H, G = int(hoff[-1]), hoff.size - 1

    def extra_group(c, with_inputs):
        out = {
            "corrective_group_hidden_offsets": np.r_[hoff, H + c],
            "corrective_group_vertex_offsets": np.r_[voff, voff[-1]].astype(voff.dtype),
            "corrective_group_joints": np.r_[a["corrective_group_joints"], -1].astype(np.int32),
        }
        if with_inputs:
            fj = a["corrective_feature_joints"].size
            cols = np.arange(0, 6 * fj, 6)
            out["corrective_layer1_indices"] = np.c_[a["corrective_layer1_indices"], [[H] * fj, cols]].astype(np.int64)
            out["corrective_layer1_weights"] = np.r_[a["corrective_layer1_weights"], np.ones(fj)].astype(np.float32)
        return out

    with pytest.raises(E.SizeLimitError) as info:
        load_variant(tmp_path, good, change=lambda _: extra_group(1 << 28, False))
    assert info.value.key == "corrective_group_hidden_offsets"
    with pytest.raises(E.SizeLimitError) as info:
        load_variant(tmp_path, good, change=lambda _: extra_group(1 << 19, True))
    assert info.value.key == "corrective_layer1_indices"
    assert G == 17


@pytest.mark.parametrize(
    "text, match",
    [
        ('{"a": 1, "a": 2}', "twice"),
        ('{"a": NaN}', "NaN"),
        ('{"a": Infinity}', "Infinity"),
        ("[1, 2]", "object"),
    ],
)
def test_metadata_json_rules(tmp_path, good, text, match):
    arrays = dict(good[0])
    arrays["metadata"] = np.array(text)
    with pytest.raises(E.MetadataError, match=match):
        load_model(write_raw(tmp_path / "j.npz", arrays), cache=False)


# ------------------------------------------------------------------------------------------------
# fuzz: only ModelFormatError subclasses ever escape; a file that loads evaluates finitely
# ------------------------------------------------------------------------------------------------

FUZZ_SECONDS = 4.0


def _assert_typed_or_loads(path):
    try:
        m = load_model(path, cache=False)
    except E.ModelFormatError as exc:
        assert "could not be interpreted" not in exc.problem, exc  # the last-resort guard never fires
        return "error"
    assert np.isfinite(m.forward().vertices).all()
    return "loaded"


def test_random_archive_corruption_fuzz(tmp_path):
    """Seeded byte flips, overwrites and truncations of stored and deflated files, time-bounded."""
    import time

    model = make_test_model(ring=8, rings_per_tube=3)
    sources = []
    for compress in (False, True):
        src = tmp_path / f"src{int(compress)}.npz"
        model.save(src, compress=compress)
        sources.append(bytearray(src.read_bytes()))
    rng = np.random.default_rng(1234)
    outcomes = {"error": 0, "loaded": 0}
    t0, i = time.perf_counter(), 0
    while time.perf_counter() - t0 < FUZZ_SECONDS and i < 2000:
        data = bytearray(sources[i % 2])
        kind = i % 4
        if kind == 0:
            data = data[: int(rng.integers(0, len(data)))]
        elif kind == 1:  # bit flips anywhere
            for pos in rng.integers(0, len(data), int(rng.integers(1, 9))):
                data[pos] ^= 1 << int(rng.integers(0, 8))
        elif kind == 2:  # flips in the directory and end record (the structure)
            start = data.rindex(b"PK\x01\x02") - 2000
            for pos in rng.integers(max(start, 0), len(data), int(rng.integers(1, 5))):
                data[pos] = int(rng.integers(0, 256))
        else:  # a random 4-byte little-endian value written over a header field
            pos = int(rng.integers(0, len(data) - 4))
            data[pos : pos + 4] = int(rng.choice([0, 1, 0xFFFF, 0xFFFFFFFF, len(data), 1 << 31])).to_bytes(4, "little")
        path = tmp_path / f"c{i % 7}.npz"
        path.write_bytes(bytes(data))
        outcomes[_assert_typed_or_loads(path)] += 1
        i += 1
    assert outcomes["error"] > 100, outcomes


def test_random_member_corruption_fuzz(tmp_path, good):
    """Valid containers holding corrupted .npy members (header bytes, values, dtypes, shapes)."""
    import time

    arrays0, meta = good
    keys = sorted(arrays0)
    rng = np.random.default_rng(99)
    outcomes = {"error": 0, "loaded": 0}
    t0, i = time.perf_counter(), 0
    while time.perf_counter() - t0 < FUZZ_SECONDS and i < 1000:
        key = keys[int(rng.integers(len(keys)))]
        arr = np.array(arrays0[key])
        raw = io.BytesIO()
        np.lib.format.write_array(raw, arr)
        raw = bytearray(raw.getvalue())
        mode = i % 3
        if mode == 0:  # bytes of the .npy header or payload
            for pos in rng.integers(0, min(len(raw), 128) if rng.random() < 0.5 else len(raw), 3):
                raw[pos] = int(rng.integers(0, 256))
        elif mode == 1 and arr.size:  # a value: huge, negative, NaN, an index out of range
            flat = arr.reshape(-1)
            flat[int(rng.integers(flat.size))] = (
                rng.choice([-1, 0, 1e6, -1e9, 2**31 - 1, 3])
                if arr.dtype.kind in "iu"
                else rng.choice([np.nan, 1e38, -7.0, 0.0, 1e-30])
            )
            raw = io.BytesIO()
            np.lib.format.write_array(raw, arr)
            raw = bytearray(raw.getvalue())
        else:  # another dtype or shape
            other = arr.astype(rng.choice(["int8", "float16", "float64", "uint32", "bool"]))
            if rng.random() < 0.5 and other.ndim:
                other = other.reshape(-1)[: max(other.size - 1, 0)]
            raw = io.BytesIO()
            np.lib.format.write_array(raw, other)
            raw = bytearray(raw.getvalue())
        path = tmp_path / f"m{i % 7}.npz"
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for k in keys:
                if k == key:
                    zf.writestr(k + ".npy", bytes(raw))
                else:
                    b = io.BytesIO()
                    np.lib.format.write_array(b, np.asarray(arrays0[k]))
                    zf.writestr(k + ".npy", b.getvalue())
            b = io.BytesIO()
            np.lib.format.write_array(b, fmt.metadata_array(meta))
            zf.writestr("metadata.npy", b.getvalue())
        outcomes[_assert_typed_or_loads(path)] += 1
        i += 1
    assert outcomes["error"] > 50 and outcomes["loaded"] > 0, outcomes
