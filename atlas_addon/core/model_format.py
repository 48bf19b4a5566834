"""The ATLAS-for-Blender model file format: key table, reader, writer and validation.

A model file is an ``.npz`` archive (a zip of ``.npy`` members), never unpickled. The normative
description is ``docs/model_format.md``; this module is its executable form and the table
:data:`KEYS` is the single list of keys (with each key's plausible value bound). Keys are grouped
in *blocks*: the ``core`` block is required, every other block is optional but all-or-nothing
(apart from keys marked optional inside a block).

Shapes use symbols that must agree across keys: ``V`` vertices, ``F`` triangles, ``J`` joints,
``I`` skin influences (1..8), ``S`` shape components, ``E`` expressions, ``A`` skeletal attributes,
``K`` skeleton components, ``P`` polygons, ``C`` polygon corners; lower-case symbols are free sizes
checked by explicit rules below.

Validation has two stages, both pure functions of their input:

* :func:`check_layout` needs only dtypes and shapes (and the metadata): keys, blocks, dtypes,
  shapes, size bounds, metadata names. :func:`read_model_file` runs it on the ``.npy`` *headers*,
  so a file is refused before any array is inflated;
* :func:`validate` runs the layout check, then the value checks of every present block from the
  table :data:`BLOCK_CHECKS` (one small function per block) and the per-key value bounds.

Every problem raises a :class:`ModelFormatError` subclass naming the key.
"""

from __future__ import annotations

import ast
import io
import json
import math
import os
import re
import stat
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from . import archive
from .atomic import replacing
from .errors import (
    DTypeMismatchError,
    FileReadError,
    IndexRangeError,
    MetadataError,
    MissingKeyError,
    NonFiniteError,
    NpyHeaderError,
    PickledDataError,
    ShapeMismatchError,
    SizeLimitError,
    TopologyError,
    UnexpectedKeyError,
    ValueRangeError,
    WeightSumError,
)

FORMAT_NAME = "atlas-blender-model"
FORMAT_VERSION = 1
MAX_INFLUENCES = 8

FLOAT = ("float16", "float32", "float64")
FLOAT32 = ("float32", "float64")
INT = ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32")

# ------------------------------------------------------------------------------------------------
# plausible bounds (docs/model_format.md §6.2): far beyond any body model, far below overflow
# ------------------------------------------------------------------------------------------------

POSITION_MAX = 100.0  # m: template, joint and end-site offsets
DISPLACEMENT_MAX = 10.0  # m per unit coefficient / attribute / activation
ATTRIBUTE_MAX = 4.0  # mean attribute value (log2 scale or fractional length)
ATTRIBUTE_BASIS_MAX = 1.0  # attribute change per unit skeletal latent
SCALE_WEIGHT_MAX = 4.0  # log2 scale per unit attribute (the built-in convention is 1)
LAYER1_MAX = 100.0  # first-layer weight / bias of the correctives (features lie in [-2, 2])
KEYPOINT_WEIGHT_MAX = 10.0
UV_MAX = 1000.0  # UDIM tiles stay far below
LATENT_MEAN_MAX = 100.0  # prior mean of unit-variance latents
COVARIANCE_MAX = 1e4  # prior covariance entries (standard deviations up to 100)
PRESET_SHAPE_MAX = 10.0  # presets must be reachable with the sliders (core.ranges.SHAPE_RANGE)
PRESET_LATENT_MAX = 20.0  # core.rigplan.LATENT_RANGE
PRESET_ATTRIBUTE_MAX = 5.0  # core.rigplan.ATTRIBUTE_RANGE
ANGLE_MAX = 2.0 * math.pi  # rad: pose limits and hand poses
BARYCENTRIC_MAX = 2.0  # |w| of a LOD weight (mild extrapolation allowed)

# Sizes: a symbol larger than this is no body model, and the derived data the engine builds from it
# (dense attribute transforms J×3×A, per-group loops, keypoint rows) stays small.
SIZE_LIMITS = {
    "V": 1 << 21,
    "F": 1 << 22,
    "J": 1024,
    "S": 1024,
    "e1": 1025,  # E + 1
    "K": 1024,
    "A": 1024,
    "P": 1 << 22,
    "C": 1 << 24,
    "fj": 1024,
    "g1": 4097,  # G + 1 corrective groups
    "r": 1024,
    "y": 4096,
}
MAX_AXIS = 1 << 26  # any other axis
MAX_HIDDEN = 1 << 20  # corrective hidden units H
MAX_DENSE_LAYER1 = 1 << 24  # Σ_g c_g · 6 · inputs_g: an engine may hold the first layer densely
MAX_KEYPOINTS = 1024
MAX_NAME_BYTES = 63  # Blender's limit for bone, vertex-group, shape-key and property names
MAX_METADATA_BYTES = 16 << 20  # the metadata member (UTF-32 in .npy)
MAX_JSON_DEPTH = 32
MAX_NPY_HEADER = 10000  # bytes of the .npy header dict (numpy's own limit)
MAX_TOTAL_BYTES = 2 << 30  # everything the archive declares, inflated
FREE_INFLATE_BYTES = 32 << 20  # up to this, any compression ratio is accepted
MAX_EXPANSION = 50  # beyond it, inflated / compressed must stay below this (real models: 1.5)


@dataclass(frozen=True)
class KeySpec:
    name: str
    block: str
    dtypes: tuple[str, ...]
    shape: tuple[str | int, ...]
    optional: bool = False  # optional inside its block
    doc: str = ""
    bound: float | None = None  # plausible max |value| (floats), docs §6.2


KEYS: tuple[KeySpec, ...] = (
    # --- core -------------------------------------------------------------------------------
    KeySpec("metadata", "core", ("unicode",), (), doc="UTF-8 JSON object, 0-d unicode array"),
    KeySpec("template", "core", FLOAT32, ("V", 3), doc="template rest surface X̄ (m)", bound=POSITION_MAX),
    KeySpec("faces", "core", INT, ("F", 3), doc="triangles, counter-clockwise seen from outside"),
    KeySpec("joint_parents", "core", INT, ("J",), doc="parent index, -1 = world; parents precede children"),
    KeySpec(
        "joint_offsets",
        "core",
        FLOAT,
        ("J", 3),
        doc="rest offset t̄ of the joint in its parent frame (m)",
        bound=POSITION_MAX,
    ),
    KeySpec(
        "joint_prerotations", "core", FLOAT, ("J", 4), doc="rest rotation R(θ̄) relative to parent, quaternion xyzw"
    ),
    KeySpec("skin_indices", "core", INT, ("V", "I"), doc="joint index per influence"),
    KeySpec("skin_weights", "core", FLOAT, ("V", "I"), doc="LBS weights, rows sum to 1, unused slots 0"),
    KeySpec(
        "shape_basis",
        "core",
        FLOAT,
        ("S", "V", 3),
        doc="surface shape components S_n (m per unit coefficient)",
        bound=DISPLACEMENT_MAX,
    ),
    KeySpec("skeleton_mean", "core", FLOAT, ("A",), doc="mean skeletal attributes ℓ̄", bound=ATTRIBUTE_MAX),
    KeySpec("skeleton_basis", "core", FLOAT, ("K", "A"), doc="skeletal components K_n", bound=ATTRIBUTE_BASIS_MAX),
    KeySpec("attribute_translation_joints", "core", INT, ("t",), doc="joint moved by a length attribute"),
    KeySpec("attribute_translation_attributes", "core", INT, ("t",), doc="attribute index"),
    KeySpec(
        "attribute_translation_vectors",
        "core",
        FLOAT,
        ("t", 3),
        doc="translation per unit attribute, parent frame (m)",
        bound=DISPLACEMENT_MAX,
    ),
    KeySpec("attribute_scale_joints", "core", INT, ("u",), doc="joint whose local space a scale attribute scales"),
    KeySpec("attribute_scale_attributes", "core", INT, ("u",), doc="attribute index"),
    KeySpec(
        "attribute_scale_weights", "core", FLOAT, ("u",), doc="log2 scale per unit attribute", bound=SCALE_WEIGHT_MAX
    ),
    # --- expressions ------------------------------------------------------------------------
    KeySpec("expression_offsets", "expressions", INT, ("e1",), doc="E+1 offsets into the two arrays below"),
    KeySpec("expression_vertices", "expressions", INT, ("n",), doc="vertex index of each stored delta"),
    KeySpec(
        "expression_deltas",
        "expressions",
        FLOAT,
        ("n", 3),
        doc="expression blend-shape deltas F_m (m)",
        bound=DISPLACEMENT_MAX,
    ),
    # --- pose correctives -------------------------------------------------------------------
    KeySpec("corrective_feature_joints", "correctives", INT, ("fj",), doc="joints whose 6D feature is input, in order"),
    KeySpec(
        "corrective_layer1_indices", "correctives", INT, (2, "l"), doc="[hidden row; feature column] of each weight"
    ),
    KeySpec(
        "corrective_layer1_weights", "correctives", FLOAT, ("l",), doc="first (sparse) layer weights", bound=LAYER1_MAX
    ),
    KeySpec(
        "corrective_layer1_bias",
        "correctives",
        FLOAT,
        ("h",),
        optional=True,
        doc="first layer bias (default 0)",
        bound=LAYER1_MAX,
    ),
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
        bound=DISPLACEMENT_MAX,
    ),
    KeySpec(
        "corrective_group_joints", "correctives", INT, ("g",), optional=True, doc="joint a group belongs to, -1 none"
    ),
    # --- keypoint regressor -----------------------------------------------------------------
    KeySpec("keypoint_indices", "keypoints", INT, (2, "z"), doc="[keypoint; column in V vertices then J joints]"),
    KeySpec("keypoint_weights", "keypoints", FLOAT, ("z",), doc="regressor weights", bound=KEYPOINT_WEIGHT_MAX),
    # --- polygons / UVs ---------------------------------------------------------------------
    KeySpec("polygon_sizes", "polygons", INT, ("P",), doc="corner count of each polygon (>= 3)"),
    KeySpec("polygon_vertices", "polygons", INT, ("C",), doc="vertex of each polygon corner"),
    KeySpec("polygon_uvs", "polygons", FLOAT, ("C", 2), optional=True, doc="UV of each polygon corner", bound=UV_MAX),
    # --- mirror symmetry ---------------------------------------------------------------------
    KeySpec("vertex_mirror", "mirror", INT, ("V",), doc="index of each vertex's mirror image (x -> -x)"),
    KeySpec("joint_mirror", "mirror", INT, ("J",), doc="index of each joint's mirror joint"),
    KeySpec("attribute_mirror", "mirror", INT, ("A",), doc="index of each attribute's mirror attribute"),
    # --- prior ------------------------------------------------------------------------------
    KeySpec(
        "prior_mean",
        "prior",
        FLOAT,
        ("ks",),
        doc="mean of [skeleton latents (K), shape latents (S)]",
        bound=LATENT_MEAN_MAX,
    ),
    KeySpec(
        "prior_covariance", "prior", FLOAT, ("ks", "ks"), doc="covariance of the same vector", bound=COVARIANCE_MAX
    ),
    # --- presets ----------------------------------------------------------------------------
    KeySpec(
        "preset_skeleton", "presets", FLOAT, ("r", "K"), doc="skeleton latents of each preset", bound=PRESET_LATENT_MAX
    ),
    KeySpec("preset_shape", "presets", FLOAT, ("r", "S"), doc="shape latents of each preset", bound=PRESET_SHAPE_MAX),
    KeySpec(
        "preset_attributes",
        "presets",
        FLOAT,
        ("r", "A"),
        optional=True,
        doc="direct attribute offsets of each preset",
        bound=PRESET_ATTRIBUTE_MAX,
    ),
    # --- end sites --------------------------------------------------------------------------
    KeySpec("end_site_parents", "end_sites", INT, ("y",), doc="joint an end site hangs from"),
    KeySpec(
        "end_site_offsets",
        "end_sites",
        FLOAT,
        ("y", 3),
        doc="rest offset in that joint's frame (m)",
        bound=POSITION_MAX,
    ),
    # --- pose limits ------------------------------------------------------------------------
    KeySpec("pose_limit_min", "pose_limits", FLOAT, ("J", 3), doc="lower Euler limit (rad)", bound=ANGLE_MAX),
    KeySpec("pose_limit_max", "pose_limits", FLOAT, ("J", 3), doc="upper Euler limit (rad)", bound=ANGLE_MAX),
)

# Hand-pose PCA (one block per side) and LODs (one block per name) have templated keys.
HAND_SIDES = ("left", "right")
_HAND_KEYS = ("joints", "mean", "components")
_LOD_KEYS = ("faces", "vertices", "weights")
_LOD_NAME = re.compile(r"^[a-z0-9_]+$")
_TEMPLATED_KEY = re.compile(
    r"^(?:hand_pca_(?:left|right)_(?:joints|mean|components)|lod_[a-z0-9_]+_(?:faces|vertices|weights))$"
)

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

# metadata name lists: field -> (size symbol or None, required with this block)
NAME_LISTS = {
    "joint_names": ("J", "core"),
    "attribute_names": ("A", "core"),
    "shape_names": ("S", None),
    "expression_names": ("E", "expressions"),
    "keypoint_names": (None, "keypoints"),
    "preset_names": ("r", "presets"),
    "end_site_names": ("y", "end_sites"),
}


def hand_key(side: str, what: str) -> str:
    return f"hand_pca_{side}_{what}"


def lod_key(name: str, what: str) -> str:
    return f"lod_{name}_{what}"


# ------------------------------------------------------------------------------------------------
# metadata
# ------------------------------------------------------------------------------------------------

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)


def _json_depth(text: str) -> int:
    """Deepest bracket nesting outside strings (vectorised: cheap even for megabytes)."""
    code = np.frombuffer(_JSON_STRING.sub("", text).encode("utf-8", "surrogatepass"), dtype=np.uint8)
    step = (np.isin(code, (0x5B, 0x7B)).astype(np.int64)) - np.isin(code, (0x5D, 0x7D))
    return int(np.cumsum(step).max(initial=0))


def _unique_pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise MetadataError("metadata", f"field {k!r} appears twice in one JSON object")
        out[k] = v
    return out


def _refuse_constant(name: str) -> None:
    raise MetadataError("metadata", f"{name} is not JSON (only finite numbers are allowed)")


def parse_metadata_text(text: str) -> dict[str, Any]:
    """The metadata JSON object; nesting depth, duplicate fields and NaN/Infinity are refused."""
    depth = _json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise MetadataError("metadata", f"JSON nests {depth} levels deep (at most {MAX_JSON_DEPTH})")
    try:
        meta = json.loads(text, object_pairs_hook=_unique_pairs, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:  # (MetadataError from the hooks passes through)
        raise MetadataError("metadata", f"not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise MetadataError("metadata", "JSON must be an object")
    return meta


def parse_metadata(arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    if "metadata" not in arrays:
        raise MissingKeyError("metadata", "required JSON metadata entry is missing")
    arr = arrays["metadata"]
    if arr.dtype.kind != "U" or arr.ndim != 0:
        raise DTypeMismatchError("metadata", f"must be a 0-d unicode array holding JSON, got {arr.dtype} {arr.shape}")
    return parse_metadata_text(str(arr[()]))


def metadata_array(meta: dict[str, Any]) -> np.ndarray:
    return np.array(json.dumps(meta, ensure_ascii=False, sort_keys=True, indent=1))


# ------------------------------------------------------------------------------------------------
# layout: what dtypes, shapes and metadata alone decide (runs on .npy headers before inflating)
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Layout:
    """Result of :func:`check_layout`: bound sizes (symbols and ``E``, ``Q``), the specs of the keys
    present, the present block instances in table order, and the metadata they were checked with."""

    sizes: dict[str, int]
    specs: dict[str, KeySpec]
    blocks: tuple[str, ...]
    meta: Mapping[str, Any]


def _dtype_name(dtype: np.dtype) -> str:
    return "unicode" if dtype.kind == "U" else dtype.name


def _check_version(version: Any) -> None:
    # bool is an int subclass in Python; JSON true/false is no version number
    if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise MetadataError(
            "metadata.format_version",
            f"unsupported version {version!r}: an integer 1..{FORMAT_VERSION} (this reader knows <= {FORMAT_VERSION})",
        )


def _check_header_fields(meta: Mapping[str, Any]) -> None:
    for field in REQUIRED_METADATA:
        if field not in meta:
            raise MetadataError(f"metadata.{field}", "required field missing")
    if meta["format"] != FORMAT_NAME:
        raise MetadataError("metadata.format", f"expected {FORMAT_NAME!r}, got {meta['format']!r}")
    _check_version(meta["format_version"])
    if meta["units"] != "m":
        raise MetadataError("metadata.units", f"must be 'm' (metres), got {meta['units']!r}")
    axes = meta["axes"]
    if not isinstance(axes, dict) or axes.get("up") != "+Z" or axes.get("forward") != "-Y":
        raise MetadataError("metadata.axes", 'must be {"up": "+Z", "forward": "-Y"} (Blender axes)')
    for field in ("name", "license"):
        if not isinstance(meta[field], str):
            raise MetadataError(f"metadata.{field}", "must be a string")


def _lod_names(meta: Mapping[str, Any]) -> list[str]:
    lods = meta.get("lod_names", [])
    if not isinstance(lods, list) or not all(isinstance(n, str) and _LOD_NAME.match(n) for n in lods):
        raise MetadataError("metadata.lod_names", "must be a list of lower-case identifiers [a-z0-9_]")
    if len(set(lods)) != len(lods):
        raise MetadataError("metadata.lod_names", "names must be unique")
    return lods


def templated_keys(meta: Mapping[str, Any]) -> dict[str, KeySpec]:
    """Key specs for hand-PCA and LOD blocks named in the metadata."""
    specs: dict[str, KeySpec] = {}
    for side in HAND_SIDES:
        blk = f"hand_pca_{side}"
        specs[hand_key(side, "joints")] = KeySpec(hand_key(side, "joints"), blk, INT, (f"hj_{side}",))
        specs[hand_key(side, "mean")] = KeySpec(hand_key(side, "mean"), blk, FLOAT, (f"hd_{side}",), bound=ANGLE_MAX)
        specs[hand_key(side, "components")] = KeySpec(
            hand_key(side, "components"), blk, FLOAT, (f"hc_{side}", f"hd_{side}"), bound=ANGLE_MAX
        )
    for name in _lod_names(meta):
        blk = f"lod_{name}"
        specs[lod_key(name, "faces")] = KeySpec(lod_key(name, "faces"), blk, INT, (f"lf_{name}", 3))
        specs[lod_key(name, "vertices")] = KeySpec(lod_key(name, "vertices"), blk, INT, (f"lv_{name}", 3))
        specs[lod_key(name, "weights")] = KeySpec(
            lod_key(name, "weights"), blk, FLOAT, (f"lv_{name}", 3), bound=BARYCENTRIC_MAX
        )
    return specs


def key_specs(meta: Mapping[str, Any]) -> dict[str, KeySpec]:
    """Every key this file may hold: the static table plus the hand-PCA and LOD keys its metadata names."""
    specs = dict(KEY_BY_NAME)
    specs.update(templated_keys(meta))
    return specs


def _check_keys(specs: dict[str, KeySpec], present: set[str]) -> tuple[str, ...]:
    """Unexpected and missing keys; returns the present blocks in table order."""
    for key in present:
        if key not in specs:
            raise UnexpectedKeyError(key, "not defined by the format (see docs/model_format.md)")
    blocks_present = {specs[k].block for k in present}
    for spec in specs.values():
        if spec.name in present or spec.optional or spec.name == "metadata":
            continue
        if spec.block.startswith("lod_"):
            raise MissingKeyError(
                spec.name,
                f"LOD {spec.block[4:]!r} is named in metadata.lod_names but its {spec.name!r} array is missing",
            )
        if spec.block == "core" or spec.block in blocks_present:
            what = "required" if spec.block == "core" else f"required by the '{spec.block}' block"
            raise MissingKeyError(spec.name, f"{what} key is missing")
    if "polygon_uvs" in present and "polygon_sizes" not in present:
        raise MissingKeyError("polygon_sizes", "polygon_uvs needs the polygons block")
    return tuple(dict.fromkeys(s.block for s in specs.values() if s.block in blocks_present))


def _bind(key: str, shape: tuple[int, ...], want_shape: tuple[str | int, ...], sizes: dict[str, int]) -> None:
    if len(shape) != len(want_shape):
        raise ShapeMismatchError(key, f"expected {len(want_shape)} dimensions {want_shape}, got shape {shape}")
    for axis, (want, got) in enumerate(zip(want_shape, shape)):
        if isinstance(want, int):
            if got != want:
                raise ShapeMismatchError(key, f"axis {axis} must be {want}, got shape {shape}")
        elif want in sizes:
            if got != sizes[want]:
                raise ShapeMismatchError(
                    key, f"axis {axis} ({want}) is {got} but other arrays give {want} = {sizes[want]}"
                )
        else:
            limit = SIZE_LIMITS.get(want, MAX_AXIS)
            if got > limit:
                raise SizeLimitError(key, f"axis {axis} ({want}) is {got}, the format allows at most {limit}")
            sizes[want] = got


def _bind_shapes(specs: dict[str, KeySpec], shapes: Mapping[str, tuple[np.dtype, tuple[int, ...]]]) -> dict[str, int]:
    sizes: dict[str, int] = {}
    for spec in specs.values():
        if spec.name not in shapes:
            continue
        dtype, shape = shapes[spec.name]
        if _dtype_name(dtype) not in spec.dtypes:
            raise DTypeMismatchError(spec.name, f"dtype {dtype} not allowed (expected one of {', '.join(spec.dtypes)})")
        if spec.name == "metadata":
            if shape != ():
                raise DTypeMismatchError("metadata", f"must be a 0-d unicode array holding JSON, got shape {shape}")
            continue
        _bind(spec.name, shape, spec.shape, sizes)
    return sizes


def _check_sizes(sizes: dict[str, int]) -> None:
    if sizes["V"] == 0 or sizes["J"] == 0:
        raise ShapeMismatchError("template", "a model needs at least one vertex and one joint")
    if not 1 <= sizes["I"] <= MAX_INFLUENCES:
        raise ShapeMismatchError("skin_indices", f"influences per vertex must be 1..{MAX_INFLUENCES}, got {sizes['I']}")
    sizes["E"] = sizes["e1"] - 1 if "e1" in sizes else 0
    if sizes.get("e1") == 0:
        raise IndexRangeError("expression_offsets", "offsets must start at 0 (E + 1 entries)")


def _check_name(field: str, i: int, name: Any, limit: bool = True) -> None:
    if not isinstance(name, str):
        raise MetadataError(f"metadata.{field}", f"entry {i} is {type(name).__name__}, names must be strings")
    if not name or any(ord(c) < 0x20 or ord(c) == 0x7F for c in name):
        raise MetadataError(f"metadata.{field}", f"entry {i} ({name!r}) is empty or holds control characters")
    try:
        n = len(name.encode("utf-8"))
    except UnicodeEncodeError:
        raise MetadataError(f"metadata.{field}", f"entry {i} ({name!r}) is not valid Unicode") from None
    if limit and n > MAX_NAME_BYTES:
        raise MetadataError(
            f"metadata.{field}", f"entry {i} ({name[:20]!r}…) is {n} UTF-8 bytes, Blender allows {MAX_NAME_BYTES}"
        )


def _check_name_list(meta: Mapping[str, Any], field: str, n: int | None) -> list[str]:
    """Non-empty strings of at most 63 UTF-8 bytes, no control characters, unique, n of them."""
    val = meta[field]
    if not isinstance(val, list):
        raise MetadataError(f"metadata.{field}", "must be a list of strings")
    if n is not None and len(val) != n:
        raise MetadataError(f"metadata.{field}", f"has {len(val)} entries, the arrays give {n}")
    for i, name in enumerate(val):
        _check_name(field, i, name)
    if len(set(val)) != len(val):
        dup = next(v for v in val if val.count(v) > 1)
        raise MetadataError(f"metadata.{field}", f"names must be unique ({dup!r} appears twice)")
    return val


def _check_names(meta: Mapping[str, Any], sizes: dict[str, int], blocks: tuple[str, ...]) -> None:
    for field, (symbol, block) in NAME_LISTS.items():
        if field in meta:
            names = _check_name_list(meta, field, sizes.get(symbol, 0) if symbol else None)
            if field == "keypoint_names":
                if len(names) > MAX_KEYPOINTS:
                    raise SizeLimitError("metadata.keypoint_names", f"{len(names)} keypoints, at most {MAX_KEYPOINTS}")
                sizes["Q"] = len(names)
        elif block is not None and block in blocks:
            raise MetadataError(f"metadata.{field}", f"missing (required by the '{block}' block)")
    _check_attribute_metadata(meta, sizes["A"])


def _check_attribute_metadata(meta: Mapping[str, Any], A: int) -> None:
    kinds = meta["attribute_kinds"]
    if not isinstance(kinds, list) or len(kinds) != A or any(k not in ("scale", "length") for k in kinds):
        raise MetadataError("metadata.attribute_kinds", f"must list 'scale' or 'length' for each of the {A} attributes")
    if "attribute_groups" in meta:
        grp = meta["attribute_groups"]
        if not isinstance(grp, list) or len(grp) != A:
            raise MetadataError("metadata.attribute_groups", f"must be a list of {A} strings")
        for i, g in enumerate(grp):
            if g != "":  # an empty group means "other"
                _check_name("attribute_groups", i, g)


def check_layout(shapes: Mapping[str, tuple[np.dtype, tuple[int, ...]]], meta: Mapping[str, Any]) -> Layout:
    """Everything dtypes, shapes and metadata decide: header fields, keys and blocks, dtypes,
    shapes agreeing across keys, size bounds and the metadata name lists."""
    _check_header_fields(meta)
    specs = key_specs(meta)
    blocks = _check_keys(specs, set(shapes))
    sizes = _bind_shapes(specs, shapes)
    _check_sizes(sizes)
    _check_names(meta, sizes, blocks)
    return Layout(sizes, {k: specs[k] for k in specs if k in shapes}, blocks, meta)


# ------------------------------------------------------------------------------------------------
# values: one small validator per block, driven by BLOCK_CHECKS
# ------------------------------------------------------------------------------------------------

Arrays = Mapping[str, np.ndarray]


def _i64(arr: np.ndarray) -> np.ndarray:
    return np.asarray(arr).astype(np.int64, copy=False)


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
    if np.any(np.diff(_i64(offs)) < 0):
        raise IndexRangeError(key, "offsets must be non-decreasing")
    if int(offs[-1]) != total:
        raise IndexRangeError(key, f"last offset {int(offs[-1])} must equal the array length {total}")


def _check_unique_within(key: str, values: np.ndarray, offsets: np.ndarray, what: str) -> None:
    """No value twice inside one segment ``values[offsets[i]:offsets[i+1]]``."""
    seg = np.repeat(np.arange(offsets.size - 1), np.diff(_i64(offsets)))
    order = np.lexsort((_i64(values), seg))
    v, s = _i64(values)[order], seg[order]
    dup = np.nonzero((v[1:] == v[:-1]) & (s[1:] == s[:-1]))[0]
    if dup.size:
        raise IndexRangeError(key, f"{what} {int(s[dup[0]])} lists vertex {int(v[dup[0]])} twice")


def _check_key_values(a: Arrays, lay: Layout) -> None:
    """Finiteness and the plausible bound of every float key present (table order)."""
    for spec in lay.specs.values():
        arr = a.get(spec.name)
        if arr is None or arr.dtype.kind != "f" or arr.size == 0:
            continue
        finite = np.isfinite(arr)
        if not finite.all():
            raise NonFiniteError(spec.name, f"{int((~finite).sum())} NaN/Inf value(s)")
        if spec.bound is not None:
            peak = float(np.abs(arr).max())
            if peak > spec.bound * (1.0 + 4.0 * float(np.finfo(arr.dtype).eps)):  # the bound as stored
                raise ValueRangeError(
                    spec.name, f"|value| reaches {peak:.4g}, the format allows at most {spec.bound:g}"
                )


def _check_skeleton(a: Arrays, lay: Layout, _: str) -> None:
    J = lay.sizes["J"]
    parents = _i64(a["joint_parents"])
    idx = np.arange(J)
    if parents[0] != -1:
        raise TopologyError("joint_parents", "joint 0 must be a root (parent -1)")
    if np.any(parents < -1) or np.any(parents >= idx):
        bad = int(np.nonzero((parents < -1) | (parents >= idx))[0][0])
        raise TopologyError(
            "joint_parents", f"joint {bad} has parent {int(parents[bad])}: parents must precede children (-1 = world)"
        )
    qn = np.linalg.norm(a["joint_prerotations"].astype(np.float64), axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-3):
        raise ShapeMismatchError("joint_prerotations", "quaternions must have unit norm (tolerance 1e-3)")
    _check_range("faces", a["faces"], 0, lay.sizes["V"])


def _check_skin(a: Arrays, lay: Layout, _: str) -> None:
    _check_range("skin_indices", a["skin_indices"], 0, lay.sizes["J"])
    w = a["skin_weights"].astype(np.float64)
    if w.size and w.min() < -1e-6:
        raise WeightSumError("skin_weights", f"negative weight {w.min():.3g}")
    sums = w.sum(axis=1)
    if np.any(np.abs(sums - 1.0) > 1e-3):
        bad = int(np.argmax(np.abs(sums - 1.0)))
        raise WeightSumError("skin_weights", f"vertex {bad} weights sum to {sums[bad]:.6f}, must be 1 (tolerance 1e-3)")


def _check_attribute_tables(a: Arrays, lay: Layout, _: str) -> None:
    kinds = lay.meta["attribute_kinds"]
    for table, want in (("translation", "length"), ("scale", "scale")):
        joints_key, attrs_key = f"attribute_{table}_joints", f"attribute_{table}_attributes"
        _check_range(joints_key, a[joints_key], 0, lay.sizes["J"])
        _check_range(attrs_key, a[attrs_key], 0, lay.sizes["A"])
        for att in np.unique(a[attrs_key]):
            if kinds[int(att)] != want:
                raise MetadataError(
                    "metadata.attribute_kinds",
                    f"attribute {int(att)} appears in the {table} table but is a '{kinds[int(att)]}' attribute",
                )


def _check_expressions(a: Arrays, lay: Layout, _: str) -> None:
    offs = a["expression_offsets"]
    _check_offsets("expression_offsets", offs, lay.sizes["n"])
    _check_range("expression_vertices", a["expression_vertices"], 0, lay.sizes["V"])
    _check_unique_within("expression_vertices", a["expression_vertices"], offs, "expression")


def _check_corrective_layer1(a: Arrays, lay: Layout, hoff: np.ndarray) -> None:
    H = int(hoff[-1])
    rows, cols = _i64(a["corrective_layer1_indices"][0]), _i64(a["corrective_layer1_indices"][1])
    _check_range("corrective_layer1_indices", rows, 0, H)
    _check_range("corrective_layer1_indices", cols, 0, 6 * lay.sizes["fj"])
    if "corrective_layer1_bias" in a and a["corrective_layer1_bias"].size != H:
        raise ShapeMismatchError("corrective_layer1_bias", f"length must be the hidden size {H}")
    # dense first layer per group (c_g × 6·inputs_g), as an engine may hold it: bounded
    group = np.searchsorted(hoff, rows, side="right") - 1
    pairs = np.unique(group * (lay.sizes["fj"] + 1) + cols // 6)
    inputs = np.bincount(pairs // (lay.sizes["fj"] + 1), minlength=hoff.size - 1)
    dense = int(np.sum(np.diff(hoff) * 6 * inputs))
    if dense > MAX_DENSE_LAYER1:
        raise SizeLimitError(
            "corrective_layer1_indices",
            f"dense first layer of the groups would hold {dense} weights (at most {MAX_DENSE_LAYER1})",
        )


def _check_correctives(a: Arrays, lay: Layout, _: str) -> None:
    V, J = lay.sizes["V"], lay.sizes["J"]
    _check_range("corrective_feature_joints", a["corrective_feature_joints"], 0, J)
    hoff, voff = _i64(a["corrective_group_hidden_offsets"]), _i64(a["corrective_group_vertex_offsets"])
    H = int(hoff[-1]) if hoff.size else 0
    _check_offsets("corrective_group_hidden_offsets", hoff, H)
    if H > MAX_HIDDEN:
        raise SizeLimitError("corrective_group_hidden_offsets", f"{H} hidden units, at most {MAX_HIDDEN}")
    _check_offsets("corrective_group_vertex_offsets", voff, lay.sizes["m"])
    _check_corrective_layer1(a, lay, hoff)
    verts = a["corrective_group_vertices"]
    _check_range("corrective_group_vertices", verts, 0, V)
    _check_unique_within("corrective_group_vertices", verts, voff, "group")
    expect_w = int(np.sum(np.diff(hoff) * np.diff(voff) * 3))
    if a["corrective_group_weights"].size != expect_w:
        raise ShapeMismatchError(
            "corrective_group_weights", f"length {a['corrective_group_weights'].size}, groups need {expect_w}"
        )
    if "corrective_group_joints" in a:
        gj = a["corrective_group_joints"]
        if gj.size != hoff.size - 1:
            raise ShapeMismatchError("corrective_group_joints", f"length must be the group count {hoff.size - 1}")
        _check_range("corrective_group_joints", gj, -1, J)


def _check_keypoints(a: Arrays, lay: Layout, _: str) -> None:
    ki = a["keypoint_indices"]
    _check_range("keypoint_indices", ki[0], 0, lay.sizes["Q"])
    _check_range("keypoint_indices", ki[1], 0, lay.sizes["V"] + lay.sizes["J"])


def _check_polygons(a: Arrays, lay: Layout, _: str) -> None:
    ps = _i64(a["polygon_sizes"])
    if ps.size and ps.min() < 3:
        raise ShapeMismatchError("polygon_sizes", "every polygon needs at least 3 corners")
    if int(ps.sum()) != lay.sizes["C"]:
        raise ShapeMismatchError("polygon_vertices", f"length {lay.sizes['C']} != sum(polygon_sizes) {int(ps.sum())}")
    _check_range("polygon_vertices", a["polygon_vertices"], 0, lay.sizes["V"])


def _check_mirror(a: Arrays, lay: Layout, _: str) -> None:
    for key, n in (
        ("vertex_mirror", lay.sizes["V"]),
        ("joint_mirror", lay.sizes["J"]),
        ("attribute_mirror", lay.sizes["A"]),
    ):
        m = _i64(a[key])
        _check_range(key, m, 0, n)
        if not np.array_equal(m[m], np.arange(n)):
            raise IndexRangeError(key, "must be an involution (mirror of the mirror is the identity)")


def psd_tolerance(cov: np.ndarray) -> float:
    """Relative tolerance of the PSD test: the storage precision times the size, at least 1e-6."""
    return max(1e-6, cov.shape[0] * float(np.finfo(cov.dtype).eps))


def _check_prior(a: Arrays, lay: Layout, _: str) -> None:
    K, S = lay.sizes["K"], lay.sizes["S"]
    if lay.sizes["ks"] != K + S:
        raise ShapeMismatchError("prior_mean", f"length must be K + S = {K + S}, got {lay.sizes['ks']}")
    cov = a["prior_covariance"].astype(np.float64)
    if not np.allclose(cov, cov.T, atol=1e-6):
        raise ShapeMismatchError("prior_covariance", "must be symmetric")
    if cov.size == 0:
        return
    try:
        eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    except np.linalg.LinAlgError:
        raise ValueRangeError("prior_covariance", "eigenvalues do not converge") from None
    scale = float(np.abs(eig).max())
    tol = psd_tolerance(a["prior_covariance"]) * scale
    if eig[0] < -tol:
        raise ValueRangeError(
            "prior_covariance",
            f"not positive semi-definite: smallest eigenvalue {eig[0]:.4g} (tolerance {tol:.2g} = "
            f"{psd_tolerance(a['prior_covariance']):.1g} × largest |eigenvalue| {scale:.4g})",
        )


def _check_end_sites(a: Arrays, lay: Layout, _: str) -> None:
    _check_range("end_site_parents", a["end_site_parents"], 0, lay.sizes["J"])


def _check_pose_limits(a: Arrays, lay: Layout, _: str) -> None:
    if np.any(a["pose_limit_min"] > a["pose_limit_max"]):
        raise ShapeMismatchError("pose_limit_min", "must not exceed pose_limit_max")


def _check_hand_pca(a: Arrays, lay: Layout, block: str) -> None:
    side = block.removeprefix("hand_pca_")
    jk = hand_key(side, "joints")
    _check_range(jk, a[jk], 0, lay.sizes["J"])
    if lay.sizes[f"hd_{side}"] != 3 * lay.sizes[f"hj_{side}"]:
        raise ShapeMismatchError(hand_key(side, "mean"), "length must be 3 x number of hand joints")


def _check_lod(a: Arrays, lay: Layout, block: str) -> None:
    name = block.removeprefix("lod_")
    _check_range(lod_key(name, "vertices"), a[lod_key(name, "vertices")], 0, lay.sizes["V"])
    _check_range(lod_key(name, "faces"), a[lod_key(name, "faces")], 0, lay.sizes[f"lv_{name}"])
    lw = a[lod_key(name, "weights")].astype(np.float64)
    if np.any(np.abs(lw.sum(axis=1) - 1.0) > 1e-3):
        raise WeightSumError(lod_key(name, "weights"), "barycentric weights must sum to 1")


# (block family, validator): families ``hand_pca`` and ``lod`` run once per present instance.
BlockCheck = Callable[[Arrays, Layout, str], None]
BLOCK_CHECKS: tuple[tuple[str, BlockCheck], ...] = (
    ("core", _check_skeleton),
    ("core", _check_skin),
    ("core", _check_attribute_tables),
    ("expressions", _check_expressions),
    ("correctives", _check_correctives),
    ("keypoints", _check_keypoints),
    ("polygons", _check_polygons),
    ("mirror", _check_mirror),
    ("prior", _check_prior),
    ("end_sites", _check_end_sites),
    ("pose_limits", _check_pose_limits),
    ("hand_pca", _check_hand_pca),
    ("lod", _check_lod),
)


def _family(block: str) -> str:
    for family in ("hand_pca", "lod"):
        if block.startswith(family + "_"):
            return family
    return block


def validate(arrays: Arrays, meta: Mapping[str, Any] | None = None) -> Layout:
    """Validate a dict of arrays (``metadata`` array optional when ``meta`` is given) against the
    format. Returns the :class:`Layout` (bound sizes V, F, J, …; keys; blocks).

    Raises a subclass of :class:`ModelFormatError` naming the key at the first problem found.
    """
    if meta is None:
        meta = parse_metadata(arrays)
    lay = check_layout({k: (v.dtype, v.shape) for k, v in arrays.items()}, meta)
    _check_key_values(arrays, lay)
    for family, check in BLOCK_CHECKS:
        for block in lay.blocks:
            if _family(block) == family:
                check(arrays, lay, block)
    return lay


# ------------------------------------------------------------------------------------------------
# reading: directory and .npy headers are checked before any array is inflated
# ------------------------------------------------------------------------------------------------

_NPY_MAGIC = b"\x93NUMPY"
_NPY_FIELDS = {"descr", "fortran_order", "shape"}


@dataclass(frozen=True)
class NpyHeader:
    dtype: np.dtype
    shape: tuple[int, ...]
    fortran_order: bool
    offset: int  # bytes before the array data


def _open(path: Path) -> BinaryIO:
    """Open a regular file; every failure is a :class:`FileReadError` (never blocks on a FIFO)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise FileReadError("<file>", f"no such file: {path}") from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise FileReadError("<file>", f"cannot access {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileReadError("<file>", f"{path} is not a regular file (an .npz model file is expected)")
    try:
        return open(path, "rb")
    except OSError as exc:
        raise FileReadError("<file>", f"cannot open {path}: {exc.strerror or exc}") from None


def _member_table(members: list[archive.Member]) -> dict[str, archive.Member]:
    """Members by key: only ``<key>.npy`` names the format can hold, each once. Inflates nothing."""
    table: dict[str, archive.Member] = {}
    for m in members:
        if m.name.endswith("/"):
            raise UnexpectedKeyError(m.name, "directory entries are not allowed (members are <key>.npy)")
        if not m.name.endswith(".npy") or "/" in m.name or "\\" in m.name:
            raise UnexpectedKeyError(m.name, "archive member is not a top-level .npy array")
        key = m.key
        if key not in KEY_BY_NAME and not _TEMPLATED_KEY.match(key):
            raise UnexpectedKeyError(key, "not defined by the format (see docs/model_format.md)")
        if key in table:
            raise UnexpectedKeyError(key, "appears twice in the archive")
        table[key] = m
    if "metadata" not in table:
        raise MissingKeyError("metadata", "required JSON metadata entry is missing")
    return table


def _check_budget(members: list[archive.Member]) -> None:
    """Declared inflated sizes: the whole archive, its expansion ratio, the metadata."""
    total = sum(m.size for m in members)
    packed = sum(m.compressed_size for m in members)
    largest = max(members, key=lambda m: m.size)
    if total > MAX_TOTAL_BYTES:
        raise SizeLimitError(
            largest.key,
            f"the archive declares {total} bytes inflated ({largest.key}: {largest.size}); at most {MAX_TOTAL_BYTES}",
        )
    if total > FREE_INFLATE_BYTES and total > MAX_EXPANSION * packed:
        raise SizeLimitError(
            largest.key,
            f"declares {largest.size} bytes; the archive would inflate {total} bytes from {packed} "
            f"(×{total / max(packed, 1):.0f}, at most ×{MAX_EXPANSION} beyond {FREE_INFLATE_BYTES} bytes): refused",
        )
    meta = next(m for m in members if m.key == "metadata")
    if meta.size > MAX_METADATA_BYTES:
        raise SizeLimitError("metadata", f"declares {meta.size} bytes, at most {MAX_METADATA_BYTES}")


def _header_dict(key: str, raw: bytes, utf8: bool) -> dict[str, Any]:
    try:
        d = ast.literal_eval(raw.decode("utf-8" if utf8 else "latin1"))
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError, UnicodeDecodeError):
        raise NpyHeaderError(key, "unreadable .npy header") from None
    if not isinstance(d, dict) or set(d) != _NPY_FIELDS:
        raise NpyHeaderError(key, f".npy header must hold exactly {sorted(_NPY_FIELDS)}")
    return d


def _header_dtype(key: str, descr: Any) -> np.dtype:
    if not isinstance(descr, str):
        raise DTypeMismatchError(key, "structured dtypes are not allowed")
    try:
        dtype = np.dtype(descr)
    except (TypeError, ValueError, SyntaxError):
        raise NpyHeaderError(key, f"unknown dtype {descr[:40]!r}") from None
    if dtype.hasobject:
        raise PickledDataError(key, "holds a pickled object array; refused (never unpickled)")
    if dtype.names is not None or dtype.subdtype is not None or dtype.itemsize == 0:
        raise DTypeMismatchError(key, f"dtype {descr!r} is not a plain scalar dtype")
    return dtype


def _header_shape(key: str, shape: Any) -> tuple[int, ...]:
    if not isinstance(shape, tuple) or len(shape) > 3:
        raise NpyHeaderError(key, "shape must be a tuple of at most 3 sizes")
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 0 for n in shape):
        raise NpyHeaderError(key, f"shape {shape!r} must hold non-negative integers")
    return shape


def read_npy_header(stream: archive.MemberStream) -> NpyHeader:
    """Parse a member's .npy header from its first bytes (at most ~10 kB are inflated)."""
    m = stream.member
    magic = stream.read(8)
    if len(magic) != 8 or magic[:6] != _NPY_MAGIC:
        raise NpyHeaderError(m.key, "not a .npy array (bad magic)")
    version = (magic[6], magic[7])
    if version not in ((1, 0), (2, 0), (3, 0)):
        raise NpyHeaderError(m.key, f".npy format version {version} is not supported (1.0, 2.0, 3.0)")
    width = 2 if version == (1, 0) else 4
    size_bytes = stream.read(width)
    hlen = int.from_bytes(size_bytes, "little")
    if len(size_bytes) != width or hlen > MAX_NPY_HEADER:
        raise NpyHeaderError(m.key, f".npy header of {hlen} bytes (at most {MAX_NPY_HEADER})")
    raw = stream.read(hlen)
    if len(raw) != hlen:
        raise NpyHeaderError(m.key, "member ends inside its .npy header")
    d = _header_dict(m.key, raw, version == (3, 0))
    dtype, shape = _header_dtype(m.key, d["descr"]), _header_shape(m.key, d["shape"])
    if not isinstance(d["fortran_order"], bool):
        raise NpyHeaderError(m.key, "fortran_order must be True or False")
    offset = 8 + width + hlen
    need = offset + math.prod(shape) * dtype.itemsize
    if need != m.size:
        raise NpyHeaderError(
            m.key, f"header declares {dtype} {shape} ({need} bytes with the header) but the member holds {m.size}"
        )
    return NpyHeader(dtype, shape, d["fortran_order"], offset)


def _payload(fh: BinaryIO, member: archive.Member, header: NpyHeader) -> bytearray:
    stream = archive.MemberStream(fh, member)
    stream.read(header.offset)
    buf = bytearray(member.size - header.offset)
    stream.read_into(memoryview(buf))
    stream.finish()
    return buf


def _read_array(fh: BinaryIO, member: archive.Member, header: NpyHeader) -> np.ndarray:
    buf = _payload(fh, member, header)
    arr = np.frombuffer(buf, dtype=header.dtype, count=math.prod(header.shape))
    return arr.reshape(header.shape, order="F" if header.fortran_order else "C")


def _read_metadata(fh: BinaryIO, member: archive.Member) -> str:
    """The metadata text: a 0-d unicode array, decoded strictly (invalid code points refused)."""
    header = read_npy_header(archive.MemberStream(fh, member))
    if header.dtype.kind != "U" or header.shape != ():
        raise DTypeMismatchError(
            "metadata", f"must be a 0-d unicode array holding JSON, got {header.dtype} {header.shape}"
        )
    codec = "utf-32-be" if header.dtype.byteorder == ">" else "utf-32-le"
    try:
        return bytes(_payload(fh, member, header)).decode(codec).rstrip("\x00")
    except UnicodeDecodeError:
        raise MetadataError("metadata", "holds invalid Unicode code points") from None


def _read(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any], str]:
    path = Path(path)
    with _open(path) as fh:
        try:
            members = archive.read_directory(fh, os.fstat(fh.fileno()).st_size)
            table = _member_table(members)
            _check_budget(members)
            text = _read_metadata(fh, table["metadata"])
            meta = parse_metadata_text(text)
            specs = key_specs(meta)
            for key in table:
                if key not in specs:  # e.g. a LOD member whose name metadata.lod_names does not list
                    raise UnexpectedKeyError(key, "not defined by the format (see docs/model_format.md)")
            headers = {key: read_npy_header(archive.MemberStream(fh, m)) for key, m in table.items()}
            check_layout({k: (h.dtype, h.shape) for k, h in headers.items()}, meta)
            arrays = {k: _read_array(fh, table[k], h) for k, h in headers.items() if k != "metadata"}
        except OSError as exc:
            raise FileReadError("<file>", f"reading {path} failed: {exc.strerror or exc}") from None
    return arrays, meta, text


def read_model_file(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a model file: ``(arrays without metadata, parsed metadata)``. Never unpickles.

    The container, member names, declared sizes, ``.npy`` headers and the layout
    (:func:`check_layout`) are checked before any array is inflated; inflation is bounded by the
    declared sizes. The values are checked by :func:`validate` (``Model`` runs it once).
    """
    arrays, meta, _ = _read(path)
    return arrays, meta


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every member as an array, ``metadata`` included (its JSON text as stored). See :func:`read_model_file`."""
    arrays, _, text = _read(path)
    arrays["metadata"] = np.array(text)
    return arrays


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------


def write_npz(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any], compress: bool = True) -> None:
    """Validate and write a model file. Deterministic: members in sorted order, fixed timestamps."""
    out = dict(arrays)
    out["metadata"] = metadata_array(meta)
    validate(out, meta)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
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
