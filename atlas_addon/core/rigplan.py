"""The rig plan: everything the Blender rig generator builds, as plain data (no bpy).

:func:`plan_rig` turns a :class:`~atlas_addon.core.model.Model` into a :class:`RigPlan`:

* one bone per joint, named like the joint, whose rest matrix is the joint's template rest frame
  ``model.joint_rest_matrices[j]`` (skeleton-aligned; the builder sets ``edit_bone.matrix`` to it and
  never lets Blender auto-orient), head at the joint, length = distance to the main child or end site,
  never connected (a connected bone ignores its pose location, which carries bone-length attributes);
* bone collections (torso, arms, legs, hands, face) derived from the joint names;
* the body mesh: vertex groups named like the joints, shape keys (Basis, one per surface component,
  one per expression, one corrective key), an Armature modifier with bind = rest;
* the parameter layout for the character's PropertyGroup (names, groups, slider ranges).

Also here, because the rig needs them and they are pure kinematics: joint classification (side,
body region, arm chains) and the pose presets (A-pose, T-pose, a demo pose) computed on the shaped
skeleton.

Why the Blender rig reproduces ``Model.forward`` exactly (verified in tests/unit/test_rigplan.py and
tests/blender/test_parity.py): Blender computes ``pose(j) = pose(p) · rest(p)⁻¹ · rest(j) · T(loc) · R · S``
with ``rest(p)⁻¹ · rest(j) = T(offset_j) · PreRot_j`` for the template rest, whereas the core computes
``world(j) = world(p) · T(offset_j + t_attr(j)) · PreRot_j · R · S``. Both agree when
``loc = PreRot_jᵀ · t_attr(j)`` and ``S = 2^σ(j)`` with ``inherit_scale = 'FULL'``; ``rotation_mode = 'XYZ'``
makes Blender's Euler matrix ``Rz·Ry·Rx`` equal ATLAS's. The Armature modifier skins the rest mesh
X̃ with ``pose(j) · rest(j)⁻¹`` = the core's ``G_j · IB_j``.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .params import Params
from .rotation import matrix_to_euler_xyz

__all__ = [
    "ATTRIBUTE_RANGE",
    "ATTRIBUTE_SOFT_RANGE",
    "BASIS_KEY",
    "BONE_COLLECTIONS",
    "CORRECTIVE_KEY",
    "EXPRESSION_GROUPS",
    "EXPRESSION_RANGE",
    "LATENT_RANGE",
    "LATENT_SOFT_RANGE",
    "POSE_PRESETS",
    "SHAPE_RANGE",
    "SHAPE_SOFT_RANGE",
    "ArmChain",
    "BoneSpec",
    "MeshSpec",
    "ModifierSpec",
    "ParamLayout",
    "RigPlan",
    "ShapeKeySpec",
    "arm_chains",
    "expression_group",
    "joint_region",
    "joint_side",
    "mesh_topology",
    "name_tokens",
    "param_layout",
    "plan_bones",
    "plan_mesh",
    "plan_rig",
    "pose_preset",
    "rig_fingerprint",
    "shape_key_coordinates",
    "vertex_group_weights",
]

# ----------------------------------------------------------------------------------------------
# constants shared with the Blender layer (props.py uses the same ranges)
# ----------------------------------------------------------------------------------------------

BONE_COLLECTIONS = ("torso", "arms", "legs", "hands", "face")
BASIS_KEY = "Basis"
CORRECTIVE_KEY = "ATLAS_corrective"

# Hard ranges of the parameters equal the shape-key slider ranges, so a driver output is never
# clamped by Blender (a shape key's value is clamped to [slider_min, slider_max], at most ±10).
SHAPE_RANGE = (-10.0, 10.0)
SHAPE_SOFT_RANGE = (-5.0, 5.0)
EXPRESSION_RANGE = (-1.0, 2.0)
LATENT_RANGE = (-20.0, 20.0)
LATENT_SOFT_RANGE = (-5.0, 5.0)
ATTRIBUTE_RANGE = (-5.0, 5.0)
ATTRIBUTE_SOFT_RANGE = (-1.0, 1.0)

MIN_BONE_LENGTH = 0.005  # m
LEAF_LENGTH_FRACTION = 0.35  # of the parent bone
LEAF_LENGTH_RANGE = (0.01, 0.06)  # m

EXPRESSION_GROUPS = ("brows", "eyes", "jaw", "mouth", "cheeks/nose", "tongue", "other")

# ----------------------------------------------------------------------------------------------
# names: tokens, sides, regions
# ----------------------------------------------------------------------------------------------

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


def _joint_collections(names: list[str], parents: np.ndarray) -> list[str]:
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


# ----------------------------------------------------------------------------------------------
# plan data
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BoneSpec:
    """One bone = one joint.

    ``matrix`` is the rest matrix in armature space (rotation of the joint's template frame, head at
    the joint, no scale): the builder assigns it to ``edit_bone.matrix`` after giving the bone its
    ``length``; ``tail = head + length · matrix[:3, 1]``.
    """

    index: int
    name: str
    parent: str | None
    parent_index: int
    matrix: np.ndarray
    length: float
    collection: str
    side: str
    length_from: str  # joint/end-site name that sets the length, or "leaf"
    inherit_scale: str = "FULL"
    use_connect: bool = False
    use_deform: bool = True
    use_local_location: bool = True
    rotation_mode: str = "XYZ"

    @property
    def head(self) -> np.ndarray:
        return self.matrix[:3, 3].copy()

    @property
    def tail(self) -> np.ndarray:
        return self.matrix[:3, 3] + self.length * self.matrix[:3, 1]


@dataclass(frozen=True)
class ShapeKeySpec:
    """A shape key. ``kind`` is basis / shape / expression / corrective; ``index`` is the parameter
    index (shape component or expression) or -1. The driver plan drives shape and expression keys."""

    name: str
    kind: str
    index: int
    slider_min: float
    slider_max: float
    value: float = 0.0
    lock_shape: bool = False


@dataclass(frozen=True)
class ModifierSpec:
    name: str
    type: str
    settings: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class MeshSpec:
    name: str
    num_vertices: int
    num_polygons: int
    polygon_kind: str  # "polygons" (authored quads) or "triangles"
    has_uvs: bool
    vertex_groups: tuple[str, ...]
    shape_keys: tuple[ShapeKeySpec, ...]
    modifiers: tuple[ModifierSpec, ...]
    smooth: bool = True

    def key(self, kind: str, index: int) -> ShapeKeySpec:
        for k in self.shape_keys:
            if k.kind == kind and k.index == index:
                return k
        raise KeyError(f"no {kind} shape key with index {index}")


@dataclass(frozen=True)
class ParamLayout:
    """Names and groups of the character's parameters (the PropertyGroup collections)."""

    shape_names: tuple[str, ...]
    expression_names: tuple[str, ...]
    expression_groups: tuple[str, ...]
    latent_names: tuple[str, ...]
    attribute_names: tuple[str, ...]
    attribute_groups: tuple[str, ...]
    attribute_kinds: tuple[str, ...]
    preset_names: tuple[str, ...]
    has_correctives: bool

    def attribute_group_names(self) -> list[str]:
        return list(dict.fromkeys(self.attribute_groups))

    def expression_group_names(self) -> list[str]:
        present = set(self.expression_groups)
        return [g for g in EXPRESSION_GROUPS if g in present]


@dataclass(frozen=True)
class RigPlan:
    name: str
    model_name: str
    fingerprint: str
    bones: tuple[BoneSpec, ...]
    collections: tuple[str, ...]
    mesh: MeshSpec
    layout: ParamLayout

    def bone(self, name: str) -> BoneSpec:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(name)


# ----------------------------------------------------------------------------------------------
# planning
# ----------------------------------------------------------------------------------------------


def rig_fingerprint(model) -> str:
    """Hash of everything the rig and its drivers are built from (joints, rest frames, attribute
    tables, bases' sizes, names). A character whose stored fingerprint differs from its model's was
    built from another model version and should be rebuilt."""
    h = hashlib.blake2b(digest_size=12)

    def add(x: Any) -> None:
        if isinstance(x, np.ndarray):
            a = np.ascontiguousarray(x, dtype=np.float64 if x.dtype.kind == "f" else np.int64)
            h.update(str(a.shape).encode())
            h.update(np.round(a, 9).tobytes() if a.dtype.kind == "f" else a.tobytes())
        else:
            h.update(repr(x).encode())

    add(model.joint_names)
    add(model.joint_parents)
    add(model.joint_offsets)
    add(model.joint_prerotations)
    add(model.attribute_names)
    add(model.attribute_translation)
    add(model.attribute_scale)
    add(model.skeleton_mean)
    add(model.skeleton_basis)
    add((model.num_vertices, model.num_shape, model.num_expression, tuple(model.expression_names)))
    return h.hexdigest()


def _children(parents: np.ndarray) -> list[list[int]]:
    ch: list[list[int]] = [[] for _ in range(parents.size)]
    for j, p in enumerate(parents):
        if p >= 0:
            ch[int(p)].append(j)
    return ch


def plan_bones(model) -> tuple[BoneSpec, ...]:
    """Bones with rest matrices = template joint frames and lengths from the main child / end site.

    The main child of a joint is the child joint or end site whose rest offset points most along the
    joint's +Y (skeleton-aligned frames put it exactly on +Y); the length is that offset's +Y
    component. Leaves without an end site get ``LEAF_LENGTH_FRACTION`` of the parent's length
    (clamped to ``LEAF_LENGTH_RANGE``).
    """
    names = model.joint_names
    parents = model.joint_parents
    J = len(names)
    rest = np.asarray(model.joint_rest_matrices, dtype=np.float64)
    children = _children(parents)
    sites: list[list[int]] = [[] for _ in range(J)]
    for s, p in enumerate(model.end_site_parents):
        sites[int(p)].append(s)
    collections = _joint_collections(names, parents)
    lengths = np.zeros(J)
    length_from: list[str] = []
    for j in range(J):
        best, best_score, best_name = 0.0, 0.5, "leaf"  # candidates must be within 60° of +Y
        cands = [(model.joint_offsets[c], names[c]) for c in children[j]]
        cands += [(model.end_site_offsets[s], model.end_site_names[s]) for s in sites[j]]
        for off, nm in cands:
            n = float(np.linalg.norm(off))
            if n < 1e-9:
                continue
            score = float(off[1]) / n
            if score > best_score + 1e-9:
                best, best_score, best_name = float(off[1]), score, nm
        lengths[j] = best
        length_from.append(best_name)
    for j in range(J):  # leaves: a fraction of the parent's bone (parents precede children)
        if length_from[j] == "leaf":
            p = int(parents[j])
            base = lengths[p] if p >= 0 else 0.1
            lengths[j] = float(np.clip(LEAF_LENGTH_FRACTION * base, *LEAF_LENGTH_RANGE))
        lengths[j] = max(lengths[j], MIN_BONE_LENGTH)
    bones = []
    for j in range(J):
        m = np.eye(4)
        m[:3, :3] = rest[j, :3, :3]
        m[:3, 3] = rest[j, :3, 3]
        p = int(parents[j])
        bones.append(
            BoneSpec(
                index=j,
                name=names[j],
                parent=names[p] if p >= 0 else None,
                parent_index=p,
                matrix=m,
                length=float(lengths[j]),
                collection=collections[j],
                side=joint_side(names[j]),
                length_from=length_from[j],
            )
        )
    return tuple(bones)


def _unique(names: Iterable[str], taken: set[str], prefix: str) -> list[str]:
    out = []
    for n in names:
        cand = n if n not in taken else f"{prefix}{n}"
        k = 1
        while cand in taken:
            cand = f"{prefix}{n}.{k:03d}"
            k += 1
        taken.add(cand)
        out.append(cand)
    return out


def param_layout(model) -> ParamLayout:
    S, E, K = model.num_shape, model.num_expression, model.num_skeleton
    shape_names = list(model.metadata.get("shape_names", [])) or [f"shape_{n:02d}" for n in range(S)]
    expr_names = list(model.expression_names) or [f"expression_{m:02d}" for m in range(E)]
    groups = [g if g else "other" for g in model.attribute_groups]
    return ParamLayout(
        shape_names=tuple(shape_names),
        expression_names=tuple(expr_names),
        expression_groups=tuple(expression_group(n) for n in expr_names),
        latent_names=tuple(f"skeleton_{k:02d}" for k in range(K)),
        attribute_names=tuple(model.attribute_names),
        attribute_groups=tuple(groups),
        attribute_kinds=tuple(model.attribute_kinds),
        preset_names=tuple(model.preset_names),
        has_correctives=bool(model.has_correctives),
    )


def plan_mesh(model, name: str = "ATLAS_body", layout: ParamLayout | None = None) -> MeshSpec:
    layout = layout or param_layout(model)
    polys = model.polygons
    taken = {BASIS_KEY, CORRECTIVE_KEY}
    shape_keys = [ShapeKeySpec(BASIS_KEY, "basis", -1, 0.0, 1.0)]
    for n, nm in enumerate(_unique(layout.shape_names, taken, "shape_")):
        shape_keys.append(ShapeKeySpec(nm, "shape", n, *SHAPE_RANGE))
    for m, nm in enumerate(_unique(layout.expression_names, taken, "expr_")):
        shape_keys.append(ShapeKeySpec(nm, "expression", m, *EXPRESSION_RANGE))
    # the live-corrective evaluator rewrites this key's coordinates; all-zero offsets until then
    shape_keys.append(ShapeKeySpec(CORRECTIVE_KEY, "corrective", -1, 0.0, 1.0, value=1.0, lock_shape=True))
    return MeshSpec(
        name=name,
        num_vertices=model.num_vertices,
        num_polygons=int(polys[0].size) if polys is not None else int(model.faces.shape[0]),
        polygon_kind="polygons" if polys is not None else "triangles",
        has_uvs=polys is not None and model.polygon_uvs is not None,
        vertex_groups=tuple(model.joint_names),
        shape_keys=tuple(shape_keys),
        modifiers=(
            ModifierSpec(
                "ATLAS_armature",
                "ARMATURE",
                {
                    "use_deform_preserve_volume": False,
                    "use_vertex_groups": True,
                    "use_bone_envelopes": False,
                    "use_multi_modifier": False,
                },
            ),
        ),
        smooth=True,
    )


def plan_rig(model, name: str = "ATLAS") -> RigPlan:
    """The complete rig plan for ``model``."""
    layout = param_layout(model)
    return RigPlan(
        name=name,
        model_name=model.name,
        fingerprint=rig_fingerprint(model),
        bones=plan_bones(model),
        collections=BONE_COLLECTIONS,
        mesh=plan_mesh(model, f"{name}_body", layout),
        layout=layout,
    )


# ----------------------------------------------------------------------------------------------
# bulk data for the mesh (the bridge writes these with foreach_set)
# ----------------------------------------------------------------------------------------------


def mesh_topology(model) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(polygon sizes (P,) int32, corner vertices (C,) int32, corner UVs (C, 2) float32 or None)."""
    polys = model.polygons
    if polys is not None:
        return polys[0], polys[1], model.polygon_uvs
    faces = model.faces
    return np.full(faces.shape[0], 3, dtype=np.int32), faces.reshape(-1).astype(np.int32), None


def vertex_group_weights(model) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per joint: (vertex indices int64, weights float32) of its non-zero skin weights."""
    idx, w = model.skin_indices, model.skin_weights
    mask = w > 0
    verts = np.nonzero(mask)[0]
    joints = idx[mask]
    weights = w[mask]
    order = np.argsort(joints, kind="stable")
    verts, joints, weights = verts[order], joints[order], weights[order]
    bounds = np.searchsorted(joints, np.arange(model.num_joints + 1))
    return [(verts[bounds[j] : bounds[j + 1]], weights[bounds[j] : bounds[j + 1]]) for j in range(model.num_joints)]


def shape_key_coordinates(model, spec: ShapeKeySpec) -> np.ndarray:
    """Absolute (V, 3) float32 coordinates of a shape key (relative to the Basis = template)."""
    x = model.template.copy()
    if spec.kind == "shape":
        x += model.shape_basis[spec.index]
    elif spec.kind == "expression":
        verts, deltas = model.expression_delta(spec.index)
        x[verts] += deltas
    return x


# ----------------------------------------------------------------------------------------------
# arm chains and pose presets
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArmChain:
    """Joints of one arm: upper (shoulder), lower (elbow), hand (wrist); ``hand_tip`` is the point
    index (joint index, or J + end-site index) that gives the hand's direction (-1 if none)."""

    side: str
    upper: int
    lower: int
    hand: int
    hand_tip: int


_UPPER = ("shoulder", "upperarm", "uparm", "humerus")
_LOWER = ("elbow", "forearm", "lowarm", "lowerarm")
_HAND = ("wrist", "hand")


def _first(model, words: tuple[str, ...], side: str, exclude: tuple[str, ...] = ()) -> int:
    for j, n in enumerate(model.joint_names):
        t = set(name_tokens(n))
        if joint_side(n) == side and t & set(words) and not t & set(exclude):
            return j
    return -1


def _is_descendant(parents: np.ndarray, j: int, ancestor: int) -> bool:
    while j >= 0:
        if j == ancestor:
            return True
        j = int(parents[j])
    return False


def arm_chains(model) -> list[ArmChain]:
    """The left and right arm chains found by name (empty if the model's names are not recognised)."""
    out = []
    parents = model.joint_parents
    for side in ("L", "R"):
        up = _first(model, _UPPER, side, ("twist",))
        lo = _first(model, _LOWER, side, ("twist",))
        ha = _first(model, _HAND, side, ("twist",))
        if min(up, lo, ha) < 0 or not (_is_descendant(parents, lo, up) and _is_descendant(parents, ha, lo)):
            continue
        tip = -1
        for s, p in enumerate(model.end_site_parents):  # an end site of the hand itself
            if int(p) == ha:
                tip = model.num_joints + s
        if tip < 0:  # else the middle finger's first joint, else the hand's first child
            kids = [c for c in range(model.num_joints) if int(parents[c]) == ha]
            mid = [c for c in kids if "middle" in name_tokens(model.joint_names[c])]
            if mid or kids:
                tip = (mid or kids)[0]
        out.append(ArmChain(side, up, lo, ha, tip))
    return out


def _point(model, state, index: int) -> np.ndarray:
    J = model.num_joints
    if index < J:
        return state.translations[index]
    s = index - J
    p = int(model.end_site_parents[s])
    return state.translations[p] + state.scales[p] * state.rotations[p] @ model.end_site_offsets[s]


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a onto unit vector b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:  # opposite: rotate by pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def _aim(model, params: Params, joint: int, target_point: int, direction: np.ndarray) -> None:
    """Set ``params.pose[joint]`` so that the segment joint -> target point points along ``direction``."""
    p = params.copy()
    p.pose[joint] = 0.0
    state = model.skeleton(p)
    d = _point(model, state, target_point) - state.translations[joint]
    if np.linalg.norm(d) < 1e-9:
        return
    frame = state.rotations[joint]  # world rotation of the joint with its own rotation zeroed
    q = _swing(frame.T @ d, frame.T @ np.asarray(direction, dtype=np.float64))
    params.pose[joint] = matrix_to_euler_xyz(q)


POSE_PRESETS = ("REST", "A_POSE", "T_POSE", "DEMO")


def pose_preset(model, params: Params | None, kind: str) -> np.ndarray:
    """Pose (J, 3) for a preset on the skeleton shaped by ``params`` (only skeleton latents and
    attributes matter; the current pose and global transform are ignored).

    * ``REST``: all zero, the model's template pose.
    * ``T_POSE``: upper arm, forearm and hand of both arms straight and horizontal, pointing sideways.
    * ``A_POSE``: the same, 45° below horizontal.
    * ``DEMO``: a relaxed stance for previews (A-pose-like arms with bent elbows, weight on one leg,
      head turned), built from the joints it can find by name.
    """
    kind = kind.upper()
    if kind not in POSE_PRESETS:
        raise ValueError(f"unknown pose preset {kind!r} (expected one of {', '.join(POSE_PRESETS)})")
    p = (params or Params()).resolved(model)
    p.pose[:] = 0.0
    p.global_rotation[:] = 0.0
    p.global_translation[:] = 0.0
    if kind == "REST":
        return p.pose
    rest_state = model.skeleton(p)
    down = {"T_POSE": 0.0, "A_POSE": 45.0, "DEMO": 62.0}[kind]
    for chain in arm_chains(model):
        sign = 1.0 if rest_state.translations[chain.hand, 0] >= rest_state.translations[chain.upper, 0] else -1.0
        a = np.radians(down)
        u = np.array([sign * np.cos(a), 0.0, -np.sin(a)])
        _aim(model, p, chain.upper, chain.lower, u)
        if kind == "DEMO":  # forearms forward, the left one more (a relaxed, asymmetric stance)
            fwd = 1.0 if chain.side == "L" else 0.45
            u2 = np.array([sign * np.cos(a) * 0.7, -fwd, -np.sin(a) * 0.9])
            _aim(model, p, chain.lower, chain.hand, u2 / np.linalg.norm(u2))
        else:
            _aim(model, p, chain.lower, chain.hand, u)
            if chain.hand_tip >= 0:
                _aim(model, p, chain.hand, chain.hand_tip, u)
    if kind == "DEMO":
        _demo_extras(model, p)
    return p.pose


def _demo_extras(model, p: Params) -> None:
    names = model.joint_names

    def find(words: tuple[str, ...], side: str, exclude: tuple[str, ...] = ("twist",)) -> int:
        return _first(model, words, side, exclude)

    # frames convention (docs/skeleton.md): +X rotation = flexion for hinges; Y = along the bone
    for side, hip_flex, knee_flex in (("L", 0.30, 0.55), ("R", -0.05, 0.08)):
        hip = find(("hip", "thigh", "upleg", "upperleg"), side)
        knee = find(("knee", "lowleg", "lowerleg"), side)
        if hip >= 0:
            p.pose[hip, 0] += hip_flex
        if knee >= 0:
            p.pose[knee, 0] += knee_flex
    head = find(("head",), "")
    if head >= 0:
        p.pose[head, 1] += 0.35
        p.pose[head, 0] += 0.08
    spines = [j for j, n in enumerate(names) if "spine" in name_tokens(n) or "chest" in name_tokens(n)]
    for j in spines:  # a slight torso twist towards the raised knee
        p.pose[j, 1] += -0.12 / max(len(spines), 1)
    for j, n in enumerate(names):
        t = set(name_tokens(n))
        if t & {"index", "middle", "ring", "pinky"} and not t & {"meta", "metacarpal"}:
            p.pose[j, 0] += 0.25
