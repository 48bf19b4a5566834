"""The ATLAS-for-Blender model file format: key table, reader, writer and validation.

A model file is an ``.npz`` archive (a zip of ``.npy`` members) read with ``allow_pickle=False``.
The normative description is ``docs/model_format.md``; this module is its executable form and the
table :data:`KEYS` is the single list of keys. Keys are grouped in *blocks*: the ``core`` block is
required, every other block is optional but all-or-nothing (apart from keys marked optional inside
a block).

Shapes use symbols that must agree across keys: ``V`` vertices, ``F`` triangles, ``J`` joints,
``I`` skin influences (1..8), ``S`` shape components, ``E`` expressions, ``A`` skeletal attributes,
``K`` skeleton components, ``P`` polygons, ``C`` polygon corners; lower-case symbols are free sizes
checked by explicit rules below.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import (
    DTypeMismatchError,
    IndexRangeError,
    MetadataError,
    MissingKeyError,
    ModelFormatError,
    NonFiniteError,
    NotAZipError,
    PickledDataError,
    ShapeMismatchError,
    TopologyError,
    UnexpectedKeyError,
    WeightSumError,
)

FORMAT_NAME = "atlas-blender-model"
FORMAT_VERSION = 1
MAX_INFLUENCES = 8

FLOAT = ("float16", "float32", "float64")
FLOAT32 = ("float32", "float64")
INT = ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32")


@dataclass(frozen=True)
class KeySpec:
    name: str
    block: str
    dtypes: tuple[str, ...]
    shape: tuple[str | int, ...]
    optional: bool = False  # optional inside its block
    doc: str = ""


KEYS: tuple[KeySpec, ...] = (
    # --- core -------------------------------------------------------------------------------
    KeySpec("metadata", "core", ("unicode",), (), doc="UTF-8 JSON object, 0-d unicode array"),
    KeySpec("template", "core", FLOAT32, ("V", 3), doc="template rest surface X̄ (m)"),
    KeySpec("faces", "core", INT, ("F", 3), doc="triangles, counter-clockwise seen from outside"),
    KeySpec("joint_parents", "core", INT, ("J",), doc="parent index, -1 = world; parents precede children"),
    KeySpec("joint_offsets", "core", FLOAT, ("J", 3), doc="rest offset t̄ of the joint in its parent frame (m)"),
    KeySpec(
        "joint_prerotations", "core", FLOAT, ("J", 4), doc="rest rotation R(θ̄) relative to parent, quaternion xyzw"
    ),
    KeySpec("skin_indices", "core", INT, ("V", "I"), doc="joint index per influence"),
    KeySpec("skin_weights", "core", FLOAT, ("V", "I"), doc="LBS weights, rows sum to 1, unused slots 0"),
    KeySpec("shape_basis", "core", FLOAT, ("S", "V", 3), doc="surface shape components S_n (m per unit coefficient)"),
    KeySpec("skeleton_mean", "core", FLOAT, ("A",), doc="mean skeletal attributes ℓ̄"),
    KeySpec("skeleton_basis", "core", FLOAT, ("K", "A"), doc="skeletal components K_n"),
    KeySpec("attribute_translation_joints", "core", INT, ("t",), doc="joint moved by a length attribute"),
    KeySpec("attribute_translation_attributes", "core", INT, ("t",), doc="attribute index"),
    KeySpec(
        "attribute_translation_vectors", "core", FLOAT, ("t", 3), doc="translation per unit attribute, parent frame (m)"
    ),
    KeySpec("attribute_scale_joints", "core", INT, ("u",), doc="joint whose local space a scale attribute scales"),
    KeySpec("attribute_scale_attributes", "core", INT, ("u",), doc="attribute index"),
    KeySpec("attribute_scale_weights", "core", FLOAT, ("u",), doc="log2 scale per unit attribute"),
    # --- expressions ------------------------------------------------------------------------
    KeySpec("expression_offsets", "expressions", INT, ("e1",), doc="E+1 offsets into the two arrays below"),
    KeySpec("expression_vertices", "expressions", INT, ("n",), doc="vertex index of each stored delta"),
    KeySpec("expression_deltas", "expressions", FLOAT, ("n", 3), doc="expression blend-shape deltas F_m (m)"),
    # --- pose correctives -------------------------------------------------------------------
    KeySpec("corrective_feature_joints", "correctives", INT, ("fj",), doc="joints whose 6D feature is input, in order"),
    KeySpec(
        "corrective_layer1_indices", "correctives", INT, (2, "l"), doc="[hidden row; feature column] of each weight"
    ),
    KeySpec("corrective_layer1_weights", "correctives", FLOAT, ("l",), doc="first (sparse) layer weights"),
    KeySpec("corrective_layer1_bias", "correctives", FLOAT, ("h",), optional=True, doc="first layer bias (default 0)"),
    KeySpec("corrective_group_hidden_offsets", "correctives", INT, ("g1",), doc="G+1 offsets: hidden units of group g"),
    KeySpec(
        "corrective_group_vertex_offsets", "correctives", INT, ("g1",), doc="G+1 offsets into corrective_group_vertices"
    ),
    KeySpec("corrective_group_vertices", "correctives", INT, ("m",), doc="vertices written by each group"),
    KeySpec(
        "corrective_group_weights",
        "correctives",
        FLOAT,
        ("w",),
        doc="second layer, per group (c_g, n_g, 3) row-major, concatenated (m)",
    ),
    KeySpec(
        "corrective_group_joints", "correctives", INT, ("g",), optional=True, doc="joint a group belongs to, -1 none"
    ),
    # --- keypoint regressor -----------------------------------------------------------------
    KeySpec("keypoint_indices", "keypoints", INT, (2, "z"), doc="[keypoint; column in V vertices then J joints]"),
    KeySpec("keypoint_weights", "keypoints", FLOAT, ("z",), doc="regressor weights"),
    # --- polygons / UVs ---------------------------------------------------------------------
    KeySpec("polygon_sizes", "polygons", INT, ("P",), doc="corner count of each polygon (>= 3)"),
    KeySpec("polygon_vertices", "polygons", INT, ("C",), doc="vertex of each polygon corner"),
    KeySpec("polygon_uvs", "polygons", FLOAT, ("C", 2), optional=True, doc="UV of each polygon corner"),
    # --- mirror symmetry ---------------------------------------------------------------------
    KeySpec("vertex_mirror", "mirror", INT, ("V",), doc="index of each vertex's mirror image (x -> -x)"),
    KeySpec("joint_mirror", "mirror", INT, ("J",), doc="index of each joint's mirror joint"),
    KeySpec("attribute_mirror", "mirror", INT, ("A",), doc="index of each attribute's mirror attribute"),
    # --- prior ------------------------------------------------------------------------------
    KeySpec("prior_mean", "prior", FLOAT, ("ks",), doc="mean of [skeleton latents (K), shape latents (S)]"),
    KeySpec("prior_covariance", "prior", FLOAT, ("ks", "ks"), doc="covariance of the same vector"),
    # --- presets ----------------------------------------------------------------------------
    KeySpec("preset_skeleton", "presets", FLOAT, ("r", "K"), doc="skeleton latents of each preset"),
    KeySpec("preset_shape", "presets", FLOAT, ("r", "S"), doc="shape latents of each preset"),
    KeySpec(
        "preset_attributes", "presets", FLOAT, ("r", "A"), optional=True, doc="direct attribute offsets of each preset"
    ),
    # --- end sites --------------------------------------------------------------------------
    KeySpec("end_site_parents", "end_sites", INT, ("y",), doc="joint an end site hangs from"),
    KeySpec("end_site_offsets", "end_sites", FLOAT, ("y", 3), doc="rest offset in that joint's frame (m)"),
    # --- pose limits ------------------------------------------------------------------------
    KeySpec("pose_limit_min", "pose_limits", FLOAT, ("J", 3), doc="lower Euler limit (rad)"),
    KeySpec("pose_limit_max", "pose_limits", FLOAT, ("J", 3), doc="upper Euler limit (rad)"),
)

# Hand-pose PCA (one block per side) and LODs (one block per name) have templated keys.
HAND_SIDES = ("left", "right")
_HAND_KEYS = ("joints", "mean", "components")
_LOD_KEYS = ("faces", "vertices", "weights")
_LOD_NAME = re.compile(r"^[a-z0-9_]+$")

KEY_BY_NAME = {k.name: k for k in KEYS}
BLOCKS = tuple(dict.fromkeys(k.block for k in KEYS))

REQUIRED_METADATA = (
    "format",
    "format_version",
    "name",
    "units",
    "axes",
    "license",
    "joint_names",
    "attribute_names",
    "attribute_kinds",
)


def hand_key(side: str, what: str) -> str:
    return f"hand_pca_{side}_{what}"


def lod_key(name: str, what: str) -> str:
    return f"lod_{name}_{what}"


# ------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Read every member of an npz file without ever unpickling. Raises typed format errors."""
    path = Path(path)
    if not path.is_file():
        raise ModelFormatError("<file>", f"no such file: {path}")
    if not zipfile.is_zipfile(path):
        raise NotAZipError("<file>", f"{path.name} is not a zip archive (an .npz model file is expected)")
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if info.is_dir():
                    continue
                name = info.filename
                if not name.endswith(".npy"):
                    raise UnexpectedKeyError(name, "archive member is not an .npy array")
                key = name[:-4]
                with zf.open(info) as fh:
                    data = fh.read()
                try:
                    arr = np.load(io.BytesIO(data), allow_pickle=False)
                except ValueError as exc:
                    if "pickle" in str(exc).lower() or "object" in str(exc).lower():
                        raise PickledDataError(key, "holds a pickled object array; refused (never unpickled)") from None
                    raise ModelFormatError(key, f"unreadable .npy member: {exc}") from None
                except Exception as exc:  # noqa: BLE001 - corrupt member
                    raise ModelFormatError(key, f"unreadable .npy member: {exc}") from None
                if arr.dtype.hasobject:
                    raise PickledDataError(key, "object dtype is not allowed")
                arrays[key] = arr
    except zipfile.BadZipFile as exc:
        raise NotAZipError("<file>", f"corrupt zip archive: {exc}") from None
    return arrays


def parse_metadata(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    if "metadata" not in arrays:
        raise MissingKeyError("metadata", "required JSON metadata entry is missing")
    arr = arrays["metadata"]
    if arr.dtype.kind != "U" or arr.ndim != 0:
        raise DTypeMismatchError("metadata", f"must be a 0-d unicode array holding JSON, got {arr.dtype} {arr.shape}")
    try:
        meta = json.loads(str(arr[()]))
    except json.JSONDecodeError as exc:
        raise MetadataError("metadata", f"not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise MetadataError("metadata", "JSON must be an object")
    return meta


# ------------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------------


def _dtype_name(arr: np.ndarray) -> str:
    if arr.dtype.kind == "U":
        return "unicode"
    return arr.dtype.name


def _check_dtype(key: str, arr: np.ndarray, allowed: tuple[str, ...]) -> None:
    if _dtype_name(arr) not in allowed:
        raise DTypeMismatchError(key, f"dtype {arr.dtype} not allowed (expected one of {', '.join(allowed)})")


def _bind(key: str, arr: np.ndarray, shape: tuple[str | int, ...], sizes: dict[str, int]) -> None:
    if arr.ndim != len(shape):
        raise ShapeMismatchError(key, f"expected {len(shape)} dimensions {shape}, got shape {arr.shape}")
    for axis, (want, got) in enumerate(zip(shape, arr.shape)):
        if isinstance(want, int):
            if got != want:
                raise ShapeMismatchError(key, f"axis {axis} must be {want}, got shape {arr.shape}")
        elif want in sizes:
            if got != sizes[want]:
                raise ShapeMismatchError(
                    key, f"axis {axis} ({want}) is {got} but other arrays give {want} = {sizes[want]}"
                )
        else:
            sizes[want] = got


def _check_finite(key: str, arr: np.ndarray) -> None:
    if arr.dtype.kind == "f" and arr.size and not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).sum())
        raise NonFiniteError(key, f"{bad} NaN/Inf value(s)")


def _check_range(key: str, arr: np.ndarray, lo: int, hi: int) -> None:
    """All entries must lie in [lo, hi)."""
    if arr.size == 0:
        return
    mn, mx = int(arr.min()), int(arr.max())
    if mn < lo or mx >= hi:
        raise IndexRangeError(key, f"indices must lie in [{lo}, {hi}), found range [{mn}, {mx}]")


def _check_offsets(key: str, offs: np.ndarray, total: int) -> None:
    if offs.size == 0 or int(offs[0]) != 0:
        raise IndexRangeError(key, "offsets must start at 0")
    if np.any(np.diff(offs.astype(np.int64)) < 0):
        raise IndexRangeError(key, "offsets must be non-decreasing")
    if int(offs[-1]) != total:
        raise IndexRangeError(key, f"last offset {int(offs[-1])} must equal the array length {total}")


def _meta_list(meta: dict, field: str, n: int, required: bool = True) -> list | None:
    if field not in meta:
        if required:
            raise MetadataError(f"metadata.{field}", "missing")
        return None
    val = meta[field]
    if not isinstance(val, list) or not all(isinstance(v, str) for v in val):
        raise MetadataError(f"metadata.{field}", "must be a list of strings")
    if len(val) != n:
        raise MetadataError(f"metadata.{field}", f"has {len(val)} entries, the arrays give {n}")
    if len(set(val)) != len(val):
        raise MetadataError(f"metadata.{field}", "names must be unique")
    return val


def templated_keys(meta: dict) -> dict[str, KeySpec]:
    """Key specs for hand-PCA and LOD blocks named in the metadata."""
    specs: dict[str, KeySpec] = {}
    for side in HAND_SIDES:
        blk = f"hand_pca_{side}"
        specs[hand_key(side, "joints")] = KeySpec(hand_key(side, "joints"), blk, INT, (f"hj_{side}",))
        specs[hand_key(side, "mean")] = KeySpec(hand_key(side, "mean"), blk, FLOAT, (f"hd_{side}",))
        specs[hand_key(side, "components")] = KeySpec(
            hand_key(side, "components"), blk, FLOAT, (f"hc_{side}", f"hd_{side}")
        )
    lods = meta.get("lod_names", [])
    if not isinstance(lods, list) or not all(isinstance(n, str) and _LOD_NAME.match(n) for n in lods):
        raise MetadataError("metadata.lod_names", "must be a list of lower-case identifiers [a-z0-9_]")
    for name in lods:
        blk = f"lod_{name}"
        specs[lod_key(name, "faces")] = KeySpec(lod_key(name, "faces"), blk, INT, (f"lf_{name}", 3))
        specs[lod_key(name, "vertices")] = KeySpec(lod_key(name, "vertices"), blk, INT, (f"lv_{name}", 3))
        specs[lod_key(name, "weights")] = KeySpec(lod_key(name, "weights"), blk, FLOAT, (f"lv_{name}", 3))
    return specs


def validate(arrays: dict[str, np.ndarray], meta: dict[str, Any] | None = None) -> dict[str, int]:
    """Validate a dict of arrays against the format. Returns the bound sizes (V, F, J, ...).

    Raises a subclass of :class:`ModelFormatError` naming the key at the first problem found.
    """
    if meta is None:
        meta = parse_metadata(arrays)
    # --- metadata header
    for field in REQUIRED_METADATA:
        if field not in meta:
            raise MetadataError(f"metadata.{field}", "required field missing")
    if meta["format"] != FORMAT_NAME:
        raise MetadataError("metadata.format", f"expected {FORMAT_NAME!r}, got {meta['format']!r}")
    if not isinstance(meta["format_version"], int) or meta["format_version"] > FORMAT_VERSION:
        raise MetadataError(
            "metadata.format_version",
            f"unsupported version {meta['format_version']!r} (this reader knows <= {FORMAT_VERSION})",
        )
    if meta["units"] != "m":
        raise MetadataError("metadata.units", f"must be 'm' (metres), got {meta['units']!r}")
    axes = meta["axes"]
    if not isinstance(axes, dict) or axes.get("up") != "+Z" or axes.get("forward") != "-Y":
        raise MetadataError("metadata.axes", 'must be {"up": "+Z", "forward": "-Y"} (Blender axes)')

    specs = dict(KEY_BY_NAME)
    specs.update(templated_keys(meta))
    # --- keys present / missing / unexpected
    for key in arrays:
        if key not in specs:
            raise UnexpectedKeyError(key, "not defined by the format (see docs/model_format.md)")
    blocks_present = {specs[k].block for k in arrays}
    for spec in specs.values():
        if spec.name in arrays or spec.optional:
            continue
        if spec.block == "core" or spec.block in blocks_present:
            what = "required" if spec.block == "core" else f"required by the '{spec.block}' block"
            raise MissingKeyError(spec.name, f"{what} key is missing")
    if "polygon_uvs" in arrays and "polygon_sizes" not in arrays:
        raise MissingKeyError("polygon_sizes", "polygon_uvs needs the polygons block")

    # --- dtypes, shapes, finiteness
    sizes: dict[str, int] = {}
    order = [s for s in specs.values() if s.name in arrays]
    for spec in order:
        arr = arrays[spec.name]
        _check_dtype(spec.name, arr, spec.dtypes)
        if spec.name != "metadata":
            _bind(spec.name, arr, spec.shape, sizes)
            _check_finite(spec.name, arr)
    V, J, n_influences = sizes["V"], sizes["J"], sizes["I"]
    A, K, S = sizes["A"], sizes["K"], sizes["S"]
    if V == 0 or J == 0:
        raise ShapeMismatchError("template", "a model needs at least one vertex and one joint")
    if not 1 <= n_influences <= MAX_INFLUENCES:
        raise ShapeMismatchError(
            "skin_indices", f"influences per vertex must be 1..{MAX_INFLUENCES}, got {n_influences}"
        )

    # --- metadata names against arrays
    _meta_list(meta, "joint_names", J)
    _meta_list(meta, "attribute_names", A)
    kinds = meta["attribute_kinds"]
    if not isinstance(kinds, list) or len(kinds) != A or any(k not in ("scale", "length") for k in kinds):
        raise MetadataError("metadata.attribute_kinds", f"must list 'scale' or 'length' for each of the {A} attributes")
    if "attribute_groups" in meta:
        grp = meta["attribute_groups"]
        if not isinstance(grp, list) or len(grp) != A:
            raise MetadataError("metadata.attribute_groups", f"must be a list of {A} strings")
    if "shape_names" in meta:
        _meta_list(meta, "shape_names", S)

    # --- skeleton
    parents = arrays["joint_parents"].astype(np.int64)
    idx = np.arange(J)
    if parents[0] != -1:
        raise TopologyError("joint_parents", "joint 0 must be a root (parent -1)")
    if np.any(parents < -1) or np.any(parents >= idx):
        bad = int(np.nonzero((parents < -1) | (parents >= idx))[0][0])
        raise TopologyError(
            "joint_parents", f"joint {bad} has parent {int(parents[bad])}: parents must precede children (-1 = world)"
        )
    qn = np.linalg.norm(arrays["joint_prerotations"].astype(np.float64), axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-3):
        raise ShapeMismatchError("joint_prerotations", "quaternions must have unit norm (tolerance 1e-3)")
    _check_range("faces", arrays["faces"], 0, V)
    _check_range("skin_indices", arrays["skin_indices"], 0, J)
    w = arrays["skin_weights"].astype(np.float64)
    if w.size and w.min() < -1e-6:
        raise WeightSumError("skin_weights", f"negative weight {w.min():.3g}")
    sums = w.sum(axis=1)
    if np.any(np.abs(sums - 1.0) > 1e-3):
        bad = int(np.argmax(np.abs(sums - 1.0)))
        raise WeightSumError("skin_weights", f"vertex {bad} weights sum to {sums[bad]:.6f}, must be 1 (tolerance 1e-3)")

    # --- attribute tables
    for table in ("translation", "scale"):
        joints_key = f"attribute_{table}_joints"
        attrs_key = f"attribute_{table}_attributes"
        _check_range(joints_key, arrays[joints_key], 0, J)
        _check_range(attrs_key, arrays[attrs_key], 0, A)
        want = "length" if table == "translation" else "scale"
        for a in np.unique(arrays[attrs_key]):
            if kinds[int(a)] != want:
                raise MetadataError(
                    "metadata.attribute_kinds",
                    f"attribute {int(a)} appears in the {table} table but is a '{kinds[int(a)]}' attribute",
                )

    # --- optional blocks
    if "expression_offsets" in arrays:
        E = sizes["e1"] - 1
        sizes["E"] = E
        _check_offsets("expression_offsets", arrays["expression_offsets"], sizes["n"])
        _check_range("expression_vertices", arrays["expression_vertices"], 0, V)
        _meta_list(meta, "expression_names", E)
    else:
        sizes["E"] = 0
    if "corrective_feature_joints" in arrays:
        _check_range("corrective_feature_joints", arrays["corrective_feature_joints"], 0, J)
        hoff = arrays["corrective_group_hidden_offsets"].astype(np.int64)
        voff = arrays["corrective_group_vertex_offsets"].astype(np.int64)
        H = int(hoff[-1]) if hoff.size else 0
        _check_offsets("corrective_group_hidden_offsets", hoff, H)
        _check_offsets("corrective_group_vertex_offsets", voff, sizes["m"])
        G = hoff.size - 1
        l1 = arrays["corrective_layer1_indices"]
        _check_range("corrective_layer1_indices", l1[0], 0, max(H, 0))
        _check_range("corrective_layer1_indices", l1[1], 0, 6 * sizes["fj"])
        _check_range("corrective_group_vertices", arrays["corrective_group_vertices"], 0, V)
        expect_w = int(np.sum(np.diff(hoff) * np.diff(voff) * 3))
        if arrays["corrective_group_weights"].size != expect_w:
            raise ShapeMismatchError(
                "corrective_group_weights", f"length {arrays['corrective_group_weights'].size}, groups need {expect_w}"
            )
        if "corrective_layer1_bias" in arrays and arrays["corrective_layer1_bias"].size != H:
            raise ShapeMismatchError("corrective_layer1_bias", f"length must be the hidden size {H}")
        if "corrective_group_joints" in arrays:
            gj = arrays["corrective_group_joints"]
            if gj.size != G:
                raise ShapeMismatchError("corrective_group_joints", f"length must be the group count {G}")
            _check_range("corrective_group_joints", gj, -1, J)
        for g in range(G):
            verts = arrays["corrective_group_vertices"][voff[g] : voff[g + 1]]
            if np.unique(verts).size != verts.size:
                raise IndexRangeError("corrective_group_vertices", f"group {g} lists a vertex twice")
    if "keypoint_indices" in arrays:
        names = meta.get("keypoint_names")
        if not isinstance(names, list):
            raise MetadataError("metadata.keypoint_names", "required by the keypoints block")
        _meta_list(meta, "keypoint_names", len(names))
        ki = arrays["keypoint_indices"]
        _check_range("keypoint_indices", ki[0], 0, len(names))
        _check_range("keypoint_indices", ki[1], 0, V + J)
    if "polygon_sizes" in arrays:
        ps = arrays["polygon_sizes"].astype(np.int64)
        if ps.size and ps.min() < 3:
            raise ShapeMismatchError("polygon_sizes", "every polygon needs at least 3 corners")
        if int(ps.sum()) != sizes["C"]:
            raise ShapeMismatchError("polygon_vertices", f"length {sizes['C']} != sum(polygon_sizes) {int(ps.sum())}")
        _check_range("polygon_vertices", arrays["polygon_vertices"], 0, V)
    if "vertex_mirror" in arrays:
        for key, n in (("vertex_mirror", V), ("joint_mirror", J), ("attribute_mirror", A)):
            m = arrays[key].astype(np.int64)
            _check_range(key, m, 0, n)
            if not np.array_equal(m[m], np.arange(n)):
                raise IndexRangeError(key, "must be an involution (mirror of the mirror is the identity)")
    if "prior_mean" in arrays:
        if sizes["ks"] != K + S:
            raise ShapeMismatchError("prior_mean", f"length must be K + S = {K + S}, got {sizes['ks']}")
        cov = arrays["prior_covariance"].astype(np.float64)
        if not np.allclose(cov, cov.T, atol=1e-6):
            raise ShapeMismatchError("prior_covariance", "must be symmetric")
    if "preset_skeleton" in arrays:
        _meta_list(meta, "preset_names", sizes["r"])
    if "end_site_parents" in arrays:
        _check_range("end_site_parents", arrays["end_site_parents"], 0, J)
        _meta_list(meta, "end_site_names", sizes["y"])
    if "pose_limit_min" in arrays and np.any(arrays["pose_limit_min"] > arrays["pose_limit_max"]):
        raise ShapeMismatchError("pose_limit_min", "must not exceed pose_limit_max")
    for side in HAND_SIDES:
        jk = hand_key(side, "joints")
        if jk in arrays:
            _check_range(jk, arrays[jk], 0, J)
            if sizes[f"hd_{side}"] != 3 * sizes[f"hj_{side}"]:
                raise ShapeMismatchError(hand_key(side, "mean"), "length must be 3 x number of hand joints")
    for name in meta.get("lod_names", []):
        _check_range(lod_key(name, "vertices"), arrays[lod_key(name, "vertices")], 0, V)
        _check_range(lod_key(name, "faces"), arrays[lod_key(name, "faces")], 0, sizes[f"lv_{name}"])
        lw = arrays[lod_key(name, "weights")].astype(np.float64)
        if np.any(np.abs(lw.sum(axis=1) - 1.0) > 1e-3):
            raise WeightSumError(lod_key(name, "weights"), "barycentric weights must sum to 1")
    return sizes


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------


def metadata_array(meta: dict[str, Any]) -> np.ndarray:
    return np.array(json.dumps(meta, ensure_ascii=False, sort_keys=True, indent=1))


def write_npz(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], compress: bool = True) -> None:
    """Validate and write a model file. Deterministic: members in sorted order, fixed timestamps."""
    out = dict(arrays)
    out["metadata"] = metadata_array(meta)
    validate(out, meta)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    comp = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(tmp, "w", compression=comp) as zf:
        for key in sorted(out):
            buf = io.BytesIO()
            arr = out[key]
            arr = arr if arr.ndim == 0 else np.ascontiguousarray(arr)
            np.lib.format.write_array(buf, arr, allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = comp
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())
    tmp.replace(path)
