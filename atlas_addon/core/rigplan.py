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

Naming rules (sides, regions, expression groups, the key names) are in :mod:`.naming`, slider
ranges in :mod:`.ranges`, pose presets in :mod:`.posing`.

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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .kinds import KeyKind, PolygonKind
from .naming import (
    BASIS_KEY,
    BONE_COLLECTIONS,
    CORRECTIVE_KEY,
    EXPRESSION_GROUPS,
    MAX_NAME_BYTES,
    expression_group,
    joint_collections,
    joint_side,
    unique_names,
)
from .ranges import EXPRESSION_RANGE, SHAPE_RANGE

__all__ = [
    "LEAF_LENGTH_FRACTION",
    "LEAF_LENGTH_RANGE",
    "MIN_BONE_LENGTH",
    "BoneSpec",
    "MeshSpec",
    "ModifierSpec",
    "ParamLayout",
    "RigPlan",
    "ShapeKeySpec",
    "mesh_topology",
    "name_problems",
    "param_layout",
    "plan_bones",
    "plan_mesh",
    "plan_rig",
    "rig_fingerprint",
    "shape_key_coordinates",
    "vertex_group_weights",
]

MIN_BONE_LENGTH = 0.005  # m
LEAF_LENGTH_FRACTION = 0.35  # of the parent bone
LEAF_LENGTH_RANGE = (0.01, 0.06)  # m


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
    """A shape key. ``kind`` (:class:`~.kinds.KeyKind`) is basis / shape / expression / corrective;
    ``index`` is the parameter index (shape component or expression) or -1. The driver plan drives
    shape and expression keys."""

    name: str
    kind: KeyKind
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
    polygon_kind: PolygonKind
    has_uvs: bool
    vertex_groups: tuple[str, ...]
    shape_keys: tuple[ShapeKeySpec, ...]
    modifiers: tuple[ModifierSpec, ...]
    smooth: bool = True

    def key(self, kind: KeyKind | str, index: int) -> ShapeKeySpec:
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


def name_problems(plan: RigPlan) -> list[str]:
    """Why Blender cannot hold the plan's bone (= joint = vertex group) names, or [] if it can.

    Bones are found by name (bone order, driver paths, vertex groups), so a name Blender would
    change breaks the character: empty, longer than :data:`~.naming.MAX_NAME_BYTES` UTF-8 bytes
    (Blender truncates it), or equal to another one. Shape-key names never need this: the plan
    clips and de-duplicates them (:func:`~.naming.unique_names`); parameters map to keys by index.
    """
    out: list[str] = []
    seen: set[str] = set()
    for b in plan.bones:
        if not b.name:
            out.append(f"joint {b.index} has an empty name")
        elif len(b.name.encode("utf-8")) > MAX_NAME_BYTES:
            out.append(f"joint name {b.name!r} is longer than Blender's {MAX_NAME_BYTES} bytes")
        if b.name in seen:
            out.append(f"joint name {b.name!r} is used twice")
        seen.add(b.name)
    return out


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
    collections = joint_collections(names, parents)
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
    shape_keys = [ShapeKeySpec(BASIS_KEY, KeyKind.BASIS, -1, 0.0, 1.0)]
    for n, nm in enumerate(unique_names(layout.shape_names, taken, "shape_")):
        shape_keys.append(ShapeKeySpec(nm, KeyKind.SHAPE, n, *SHAPE_RANGE))
    for m, nm in enumerate(unique_names(layout.expression_names, taken, "expr_")):
        shape_keys.append(ShapeKeySpec(nm, KeyKind.EXPRESSION, m, *EXPRESSION_RANGE))
    # the live-corrective evaluator rewrites this key's coordinates; all-zero offsets until then
    shape_keys.append(ShapeKeySpec(CORRECTIVE_KEY, KeyKind.CORRECTIVE, -1, 0.0, 1.0, value=1.0, lock_shape=True))
    return MeshSpec(
        name=name,
        num_vertices=model.num_vertices,
        num_polygons=int(polys[0].size) if polys is not None else int(model.faces.shape[0]),
        polygon_kind=PolygonKind.POLYGONS if polys is not None else PolygonKind.TRIANGLES,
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
    if spec.kind == KeyKind.SHAPE:
        x += model.shape_basis[spec.index]
    elif spec.kind == KeyKind.EXPRESSION:
        verts, deltas = model.expression_delta(spec.index)
        x[verts] += deltas
    return x
