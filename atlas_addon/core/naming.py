"""Naming rules: how the add-on reads joint and shape names, and the names it gives.

Reading: :func:`name_tokens` splits a name into lower-case words (snake_case, camelCase, digits and
dots all separate words), from which :func:`joint_side` (``L``/``R``/centre), :func:`joint_region`
(the bone collection of a joint) and :func:`expression_group` (the Face panel's groups) are derived.
The rules know the usual conventions (``_l``/``_r``, ``.L``/``.R``, ``l_``/``r_`` prefixes,
``left``/``right`` words, ARKit's ``eyeBlinkLeft``) so a model file from another tool gets sensible
collections and groups without a mapping table; unknown joints inherit their parent's region.

Giving: the two shape keys every body has (:data:`BASIS_KEY`, :data:`CORRECTIVE_KEY`) and
:func:`unique_names`, which keeps names unique when a model's shape or expression names collide with
them or with each other (Blender would otherwise append ``.001`` and break the driver paths) and
short enough for Blender (:data:`MAX_NAME_BYTES`: Blender silently truncates longer names).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import numpy as np

__all__ = [
    "BASIS_KEY",
    "BONE_COLLECTIONS",
    "CORRECTIVE_KEY",
    "EXPRESSION_GROUPS",
    "MAX_NAME_BYTES",
    "clip_name",
    "expression_group",
    "joint_collections",
    "joint_region",
    "joint_side",
    "name_tokens",
    "unique_names",
]

#: bone collections of a character = the body regions joints are classified into
BONE_COLLECTIONS = ("torso", "arms", "legs", "hands", "face")
#: UI groups of expressions (Face panel), in display order
EXPRESSION_GROUPS = ("brows", "eyes", "jaw", "mouth", "cheeks/nose", "tongue", "other")
BASIS_KEY = "Basis"
#: the body's corrective shape key (the shape-key sink of the live correctives)
CORRECTIVE_KEY = "ATLAS_corrective"
#: Blender's limit for datablock, bone, vertex-group and shape-key names (MAX_NAME - 1), UTF-8 bytes
MAX_NAME_BYTES = 63

_CAMEL = re.compile(r"(?<=[a-z])(?=[A-Z])")


def name_tokens(name: str) -> list[str]:
    """Lower-case word tokens of a joint/shape name: ``"index_meta_l"`` -> ``["index", "meta", "l"]``,
    ``"thumb1_l"`` -> ``["thumb", "l"]``, ``"browDownLeft"`` -> ``["brow", "down", "left"]``."""
    parts = re.split(r"[^A-Za-z]+", _CAMEL.sub("_", name))
    return [p.lower() for p in parts if p]


def joint_side(name: str) -> str:
    """``'L'``, ``'R'`` or ``''`` (centre) from the usual naming conventions
    (``_l``/``_r``, ``.L``/``.R``, ``l_``/``r_`` prefixes, ``left``/``right`` words)."""
    tokens = name_tokens(name)
    if not tokens:
        return ""
    if tokens[-1] in ("l", "left") or tokens[0] in ("l", "left") or "left" in tokens:
        return "L"
    if tokens[-1] in ("r", "right") or tokens[0] in ("r", "right") or "right" in tokens:
        return "R"
    return ""


_REGION_WORDS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("face", ("jaw", "eye", "tongue", "teeth", "brow", "lip", "nose", "cheek", "mouth", "chin", "eyelid", "ear")),
    ("hands", ("thumb", "index", "middle", "ring", "pinky", "finger", "meta", "metacarpal", "palm", "carpal")),
    (
        "arms",
        (
            "clavicle",
            "scapula",
            "shoulder",
            "upperarm",
            "uparm",
            "elbow",
            "forearm",
            "lowarm",
            "wrist",
            "arm",
            "hand",
            "humerus",
            "radius",
            "ulna",
        ),
    ),
    (
        "legs",
        (
            "hip",
            "thigh",
            "upleg",
            "upperleg",
            "knee",
            "lowleg",
            "lowerleg",
            "shin",
            "calf",
            "ankle",
            "talocrural",
            "subtalar",
            "ball",
            "foot",
            "toe",
            "heel",
            "leg",
            "femur",
            "tibia",
        ),
    ),
    (
        "torso",
        ("root", "pelvis", "spine", "chest", "neck", "head", "torso", "hips", "abdomen", "body", "world", "waist"),
    ),
)


def joint_region(name: str) -> str | None:
    """Body region (one of :data:`BONE_COLLECTIONS`) from a joint name, or None if unknown."""
    tokens = set(name_tokens(name))
    for region, words in _REGION_WORDS:
        if tokens & set(words):
            return region
    return None


def joint_collections(names: Sequence[str], parents: np.ndarray) -> list[str]:
    """Region of every joint; unknown names inherit the parent's region (torso at the top)."""
    out: list[str] = []
    for j, name in enumerate(names):
        region = joint_region(name)
        if region is None:
            p = int(parents[j])
            region = out[p] if p >= 0 else "torso"
        out.append(region)
    return out


_EXPR_RULES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("tongue", ("tongue",)),
    ("brows", ("brow", "brows", "forehead")),
    ("eyes", ("eye", "blink", "squint", "wide", "eyelid", "lid", "look")),
    ("jaw", ("jaw", "chin")),
    ("cheeks/nose", ("cheek", "nose", "sneer", "nostril", "puff")),
    (
        "mouth",
        (
            "mouth",
            "lip",
            "lips",
            "smile",
            "frown",
            "pucker",
            "funnel",
            "dimple",
            "press",
            "roll",
            "shrug",
            "stretch",
            "upper",
            "lower",
            "close",
            "kiss",
        ),
    ),
)


def expression_group(name: str) -> str:
    """UI group of an expression (ARKit-style names): brows, eyes, jaw, mouth, cheeks/nose, tongue, other."""
    tokens = name_tokens(name)
    if not tokens:
        return "other"
    first = tokens[0]
    for group, words in _EXPR_RULES:  # the leading word decides (ARKit: "eyeBlinkLeft", "mouthSmile...")
        if first in words:
            return group
    tset = set(tokens)
    for group, words in _EXPR_RULES:
        if tset & set(words):
            return group
    return "other"


def clip_name(name: str, limit: int = MAX_NAME_BYTES) -> str:
    """``name`` cut to at most ``limit`` UTF-8 bytes on a character boundary (what Blender keeps)."""
    raw = name.encode("utf-8")
    return name if len(raw) <= limit else raw[:limit].decode("utf-8", errors="ignore")


def unique_names(names: Iterable[str], taken: set[str], prefix: str) -> list[str]:
    """``names`` made unique against ``taken`` (updated) and clipped to :data:`MAX_NAME_BYTES`: a
    clash gets ``prefix``, then ``.001``, ... (names that fit and do not clash are kept as they are)."""
    out = []
    for n in names:
        cand = clip_name(n)
        if cand in taken:
            cand = clip_name(f"{prefix}{n}")
        k = 1
        while cand in taken:
            suffix = f".{k:03d}"
            cand = clip_name(f"{prefix}{n}", MAX_NAME_BYTES - len(suffix)) + suffix
            k += 1
        taken.add(cand)
        out.append(cand)
    return out
