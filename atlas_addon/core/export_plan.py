"""The export plan: what a clean export copy of a character holds, as plain data (no bpy).

Engines and DCC tools expect a skinned character whose *rest* is the character: the armature rest
pose is the shaped skeleton and the bind mesh is the identity's surface, so the file shows the right
height and limb lengths without any animation, and animation is joint rotations (+ root
translation) only. The Blender rig stores the identity differently (template rest + pose-bone
location/scale channels + driven shape keys), which every exporter loses in some way
(docs/export.md). :func:`plan_export` turns a model, an identity and sampled frames into:

* :class:`RestSkeleton` — FK of the identity at zero pose (computed from the core, never read from
  how a rig stores its identity). Rest orientations are the model's skeleton-aligned joint frames
  (skeletal attributes change lengths and scales, never rest rotations). **Per-joint scale
  attributes** are baked: the exported skeleton has unit scale at every joint; a joint's scale
  moves its children (their rest offsets are scaled) and sizes the surface around it (it is in the
  bind mesh). Because ``G_k S_k⁻¹`` (posed times inverse shaped rest) has no scale, animation needs
  no scale channels either.
* the **bind mesh** ``b = LBS(X̃(identity), shaped rest)`` = ``Model.forward`` of the identity at
  zero pose without correctives.
* **morph targets** in bind space (sparse: vertex indices + deltas): the expressions under their
  model names (ARKit names on the default body), optionally the surface shape components, and
  corrective targets.
* per sampled frame: bone rotations relative to the rest (quaternions), root locations, and the
  weight of every morph target.

Exactness. The model skins the template surface with the template inverse bind; an engine skins
the bind mesh with the shaped rest. Both agree at rest, but in blend regions where influencing
joints were reshaped differently they disagree when posed (≈ the difference of the joints' rest
displacements × the relative rotation; up to ~2 mm on the default body's demo pose). With
``exact=True`` (default) each frame's corrective target is solved per vertex so that the file's
LBS reproduces ``Model.forward`` (pose correctives included) at that frame:
``(Σ_k w_k R_k) b' = v − Σ_k w_k t_k`` with ``[R_k | t_k] = P_k E_k⁻¹``. The corrective target is
``b' − b − Σ ψ e'`` (sparse: entries below ``threshold`` are dropped). With ``exact=False`` it
holds only the pose correctives mapped to bind space, and the file is plain LBS of the bind mesh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from .bakeplan import BakeSchedule, KeyAssigner
from .errors import AtlasError, ParamsError
from .lod import lod_mesh
from .naming import BASIS_KEY, unique_names
from .params import Params
from .rigplan import param_layout, plan_bones
from .rotation import matrix_to_quat_xyzw, quat_xyzw_to_matrix
from .skinning import SkinSlots

__all__ = [
    "CORRECTIVE_MODES",
    "CORRECTIVE_TARGET",
    "CORRECTIVE_TARGET_PREFIX",
    "FORMATS",
    "FORMAT_EXTENSIONS",
    "PRESETS",
    "ExportError",
    "ExportPlan",
    "ExportSettings",
    "FrameSample",
    "MorphTarget",
    "Preset",
    "RestSkeleton",
    "check_identity_constant",
    "default_preset",
    "export_file_name",
    "export_settings",
    "plan_export",
    "plan_lbs",
    "posed_from_basis",
    "rest_skeleton",
    "validate_samples",
]

FORMATS = ("FBX", "GLTF", "USD")
FORMAT_EXTENSIONS: dict[str, tuple[str, ...]] = {
    "FBX": (".fbx",),
    "GLTF": (".glb", ".gltf"),
    "USD": (".usdc", ".usda", ".usd"),
}
CORRECTIVE_MODES = ("AUTO", "ON", "OFF")
CORRECTIVE_TARGET = "ATLAS_corrective"
CORRECTIVE_TARGET_PREFIX = "ATLAS_corrective_"
#: m: corrective/shape target entries smaller than this are not written (sparse targets)
DEFAULT_THRESHOLD = 1e-6


class ExportError(AtlasError):
    """An export cannot be done as asked (bad settings, unwritable path, ...)."""


# ----------------------------------------------------------------------------------------------
# presets (settings as data; the Blender writers pass ``exporter`` to the format's operator)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Preset:
    """A target pipeline. ``exporter[format]`` are the keyword arguments of Blender's exporter
    operator for that format (everything that matters is explicit, so Blender's defaults can change
    without changing our files); ``suffix`` names files ``{character}{suffix}.{ext}``."""

    name: str
    label: str
    description: str
    formats: tuple[str, ...]  # formats this preset is for; the first is its default
    up_axis: str  # world up axis in the file ('Y' or 'Z')
    unit: str  # length unit of the file's coordinates
    suffix: str
    extension: dict[str, str]
    exporter: dict[str, dict[str, Any]]
    notes: str = ""


_FBX_COMMON: dict[str, Any] = dict(
    use_selection=False,
    object_types={"ARMATURE", "MESH"},
    use_mesh_modifiers=False,  # the copy has only its Armature modifier; any other would drop blend shapes
    mesh_smooth_type="FACE",
    use_triangles=False,
    add_leaf_bones=False,
    primary_bone_axis="Y",
    secondary_bone_axis="X",
    use_armature_deform_only=True,
    armature_nodetype="NULL",
    global_scale=1.0,
    apply_unit_scale=True,
    apply_scale_options="FBX_SCALE_ALL",  # unit scale in the file header: every node keeps scale 1
    use_custom_props=False,
    bake_anim_use_all_bones=True,
    bake_anim_use_nla_strips=False,
    bake_anim_use_all_actions=False,
    bake_anim_force_startend_keying=True,
    bake_anim_step=1.0,
    bake_anim_simplify_factor=0.0,  # keep every sampled key (no curve simplification)
    path_mode="AUTO",
    embed_textures=False,
    use_metadata=True,
)

_GLTF_COMMON: dict[str, Any] = dict(
    export_yup=True,
    export_apply=False,
    export_texcoords=True,
    export_normals=True,
    export_materials="EXPORT",
    export_skins=True,
    export_all_influences=True,  # JOINTS_1/WEIGHTS_1: all 8 influences, no truncation to 4
    export_def_bones=True,
    export_leaf_bone=False,
    export_hierarchy_flatten_bones=False,
    export_morph=True,
    export_morph_normal=False,  # normal deltas double the morph data; engines recompute shading
    export_morph_tangent=False,
    export_try_sparse_sk=True,
    export_try_omit_sparse_sk=False,
    export_morph_animation=True,
    export_morph_reset_sk_data=True,
    export_cameras=False,
    export_lights=False,
    export_extras=False,
    export_attributes=False,
    use_active_scene=True,
    export_animation_mode="SCENE",
    export_anim_scene_split_object=False,
    export_force_sampling=True,
    export_frame_step=1,
    export_optimize_animation_size=False,
    export_anim_slide_to_zero=True,  # clips start at 0 s (the first exported frame)
    export_reset_pose_bones=False,
    export_rest_position_armature=True,
    export_current_frame=False,
    export_bake_animation=False,
)

_USD_COMMON: dict[str, Any] = dict(
    selected_objects_only=False,
    export_meshes=True,
    export_armatures=True,
    only_deform_bones=True,
    export_shapekeys=True,
    export_uvmaps=True,
    export_normals=True,
    export_materials=True,
    generate_preview_surface=True,
    export_lights=False,
    export_cameras=False,
    export_curves=False,
    export_points=False,
    export_volumes=False,
    export_hair=False,
    export_custom_properties=False,
    use_instancing=False,
    evaluation_mode="RENDER",
    export_subdivision="IGNORE",
    convert_orientation=False,
    xform_op_mode="TRS",
    convert_scene_units="METERS",
    meters_per_unit=1.0,
    merge_parent_xform=False,
    triangulate_meshes=False,
)

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            name="UNITY",
            label="Unity",
            description="FBX for Unity: Y up, metres, scale 1 at every node, no leaf bones, 8 influences",
            formats=("FBX", "GLTF"),
            up_axis="Y",
            unit="m",
            suffix="_unity",
            extension={"FBX": ".fbx", "GLTF": ".glb"},
            exporter={
                "FBX": {**_FBX_COMMON, "axis_forward": "-Z", "axis_up": "Y", "bake_space_transform": True},
                "GLTF": {**_GLTF_COMMON, "export_format": "GLB"},
            },
            notes="Unity imports the file unit (m) with Convert Units on; blend shapes keep their names; "
            "set Skin Weights to 'Custom' with 8 bones for the full skinning",
        ),
        Preset(
            name="UNREAL",
            label="Unreal",
            description="FBX for Unreal Engine: Z up, metres in the header (imported as cm), scale 1 at every "
            "node, no leaf bones, 8 influences",
            formats=("FBX",),
            up_axis="Z",
            unit="m",
            suffix="_unreal",
            extension={"FBX": ".fbx"},
            exporter={"FBX": {**_FBX_COMMON, "axis_forward": "Y", "axis_up": "Z", "bake_space_transform": False}},
            notes="Unreal converts the header unit to centimetres on import; morph targets keep their names",
        ),
        Preset(
            name="USD",
            label="USD (render/DCC)",
            description="USD for render and DCC pipelines: UsdSkel skeleton + bound blend shapes, Z up, metres",
            formats=("USD",),
            up_axis="Z",
            unit="m",
            suffix="",
            extension={"USD": ".usdc"},
            exporter={"USD": dict(_USD_COMMON)},
            notes="metersPerUnit 1, upAxis Z; optional time-sampled points (an exact geometry cache)",
        ),
        Preset(
            name="WEB",
            label="Web / glTF",
            description="glTF binary for the web (three.js, Babylon, model-viewer): +Y up, metres, all "
            "influences (JOINTS_1/WEIGHTS_1), sparse morph targets",
            formats=("GLTF",),
            up_axis="Y",
            unit="m",
            suffix="",
            extension={"GLTF": ".glb"},
            exporter={"GLTF": {**_GLTF_COMMON, "export_format": "GLB"}},
            notes="validates with 0 errors and 0 warnings in the Khronos glTF validator",
        ),
    )
}

_DEFAULT_PRESET = {"FBX": "UNITY", "GLTF": "WEB", "USD": "USD"}


def default_preset(fmt: str) -> str:
    return _DEFAULT_PRESET[_format(fmt)]


def _format(fmt: str) -> str:
    f = str(fmt).upper().lstrip(".")
    f = {"GLB": "GLTF", "USDC": "USD", "USDA": "USD"}.get(f, f)
    if f not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r} (choose from {', '.join(FORMATS)})")
    return f


# ----------------------------------------------------------------------------------------------
# settings
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportSettings:
    """Everything an export needs besides the character and the path (validated by :func:`export_settings`).

    animation : export the frame range (else the current frame as a static character)
    frame_start, frame_end, frame_step : the range (None = the scene's)
    correctives : 'AUTO' (as the character shows them: its live switch), 'ON', 'OFF'
    exact : write the skinning difference into the corrective targets (file == Model.forward)
    expressions : expressions as named morph targets (else folded into the corrective target)
    shape_targets : also the surface shape components as morph targets (weight 0)
    usd_points : USD only: time-sampled mesh points (an exact geometry cache) instead of UsdSkel
    threshold : m; smaller corrective/shape target entries are not written
    lod : the mesh to write: None = the one the character shows, "" / "full" = the full mesh, or
        one of the model's levels of detail
    """

    format: str
    preset: str
    animation: bool = False
    frame_start: int | None = None
    frame_end: int | None = None
    frame_step: int = 1
    correctives: str = "AUTO"
    exact: bool = True
    expressions: bool = True
    shape_targets: bool = False
    usd_points: bool = False
    threshold: float = DEFAULT_THRESHOLD
    lod: str | None = None

    @property
    def preset_data(self) -> Preset:
        return PRESETS[self.preset]

    def exporter_kwargs(self, extension: str) -> dict[str, Any]:
        """Keyword arguments for Blender's exporter operator (without the file path)."""
        kw = dict(self.preset_data.exporter[self.format])
        if self.format == "GLTF":
            kw["export_format"] = "GLB" if extension == ".glb" else "GLTF_SEPARATE"
            # static: the pose in the node transforms, the weights in mesh.weights; animated: the rest
            # in the nodes and one animation (all objects merged) sampled at every exported frame
            kw["export_animations"] = self.animation
            kw["export_rest_position_armature"] = self.animation
            kw["export_frame_step"] = int(self.frame_step)
        elif self.format == "FBX":
            kw["bake_anim"] = self.animation
            kw["bake_anim_step"] = float(self.frame_step)
        elif self.format == "USD":
            kw["export_animation"] = True  # binds the SkelAnimation (static exports: one time sample)
            if self.usd_points:
                kw["export_armatures"] = False
                kw["export_shapekeys"] = False
        return kw

    def replace(self, **changes) -> ExportSettings:
        return export_settings(**{**self.__dict__, **changes})


def export_settings(format: str, preset: str | None = None, **options) -> ExportSettings:
    """Validated :class:`ExportSettings` (typed :class:`ExportError` naming the bad option)."""
    fmt = _format(format)
    name = (preset or default_preset(fmt)).upper()
    if name not in PRESETS:
        raise ExportError(f"unknown export preset {preset!r} (choose from {', '.join(PRESETS)})")
    pr = PRESETS[name]
    if fmt not in pr.formats:
        raise ExportError(f"preset '{pr.label}' is for {', '.join(pr.formats)}, not {fmt}")
    known = set(ExportSettings.__dataclass_fields__) - {"format", "preset"}
    unknown = set(options) - known
    if unknown:
        raise ExportError(f"unknown export option(s): {', '.join(sorted(unknown))}")
    s = ExportSettings(format=fmt, preset=name, **options)
    if s.correctives not in CORRECTIVE_MODES:
        raise ExportError(f"correctives must be one of {', '.join(CORRECTIVE_MODES)}, not {s.correctives!r}")
    if int(s.frame_step) < 1:
        raise ExportError("frame_step must be at least 1")
    if s.frame_start is not None and s.frame_end is not None and s.frame_end < s.frame_start:
        raise ExportError(f"empty frame range {s.frame_start}..{s.frame_end}")
    if not (np.isfinite(s.threshold) and 0.0 <= s.threshold <= 1e-3):
        raise ExportError("threshold must be between 0 and 1e-3 m")
    if s.usd_points and fmt != "USD":
        raise ExportError("usd_points applies to USD exports only")
    return s


def export_file_name(character: str, settings: ExportSettings, extension: str | None = None) -> str:
    """File name from the preset's naming rule: ``{character}{suffix}{ext}`` (``/`` etc. replaced)."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in character) or "ATLAS"
    ext = extension or settings.preset_data.extension[settings.format]
    return f"{safe}{settings.preset_data.suffix}{ext}"


# ----------------------------------------------------------------------------------------------
# plan data
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RestSkeleton:
    """The exported rest: world matrices ``[R | t]`` (unit scale) of the shaped skeleton at zero pose.

    ``scales`` are the per-joint scales of the identity that the bind mesh and the joint positions
    absorb (documentation and tests); ``lengths`` are bone lengths (main child / end site distance)."""

    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int64, -1 = root
    matrices: np.ndarray  # (J, 4, 4) float64
    lengths: np.ndarray  # (J,)
    scales: np.ndarray  # (J,)

    @property
    def roots(self) -> np.ndarray:
        return np.nonzero(self.parents < 0)[0]

    def local_matrices(self) -> np.ndarray:
        """Rest of each joint relative to its parent (roots: world)."""
        out = self.matrices.copy()
        has = self.parents >= 0
        out[has] = _inv_rigid(self.matrices[self.parents[has]]) @ self.matrices[has]
        return out


@dataclass(frozen=True)
class MorphTarget:
    """A morph target in bind space: ``bind[indices] += weight * deltas``. ``kind``: expression /
    shape / corrective; ``index`` is the model's expression or shape component (or -1)."""

    name: str
    kind: str
    index: int
    indices: np.ndarray  # (n,) int32, ascending
    deltas: np.ndarray  # (n, 3) float32

    def dense(self, num_vertices: int) -> np.ndarray:
        out = np.zeros((num_vertices, 3), dtype=np.float32)
        out[self.indices] = self.deltas
        return out


@dataclass(frozen=True)
class FrameSample:
    """One sampled frame: the character's parameters there (identity fields are ignored: the
    export uses one identity for the whole range)."""

    frame: int
    params: Params


@dataclass
class ExportPlan:
    """Everything the Blender export copy is built from (see the module docstring)."""

    name: str
    settings: ExportSettings
    identity: Params
    skeleton: RestSkeleton
    bind_vertices: np.ndarray  # (V, 3) float32
    skin_indices: np.ndarray  # (V, I) int64
    skin_weights: np.ndarray  # (V, I) float32
    targets: list[MorphTarget]
    frames: list[int]
    frame_params: list[Params]  # full parameters per frame (identity applied): the reference for checks
    rotations: np.ndarray  # (F, J, 4) float64 quaternions xyzw: bone rotation relative to its rest
    locations: np.ndarray  # (F, J, 3) float64: bone translation relative to its rest (zero except roots)
    weights: np.ndarray  # (F, T) float64: morph-target weights per frame
    correctives_on: bool
    schedule: BakeSchedule | None = None  # corrective keys of an animation
    max_plan_error: float = 0.0  # m: worst |LBS of the written data - Model.forward| over the frames
    max_compensation: float = 0.0  # m: largest skinning-difference term folded into the correctives
    info: dict[str, Any] = field(default_factory=dict)
    surface: Any = None  # core.lod.LodMesh of the exported mesh (the full mesh or a level of detail)

    @property
    def lod(self) -> str:
        return self.surface.name if self.surface is not None else ""

    @property
    def topology(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(polygon sizes, corner vertices, corner UVs or None) of the exported mesh."""
        return self.surface.sizes, self.surface.corners, self.surface.uvs

    def to_mesh(self, full: np.ndarray) -> np.ndarray:
        """Full-resolution per-vertex data (e.g. ``Model.forward(...).vertices``) on the exported mesh."""
        return self.surface.map(np.asarray(full, dtype=np.float64)) if self.lod else np.asarray(full)

    @property
    def num_vertices(self) -> int:
        return int(self.bind_vertices.shape[0])

    @property
    def max_influences(self) -> int:
        return int(np.count_nonzero(self.skin_weights > 0, axis=1).max(initial=0))

    def target(self, name: str) -> MorphTarget:
        for t in self.targets:
            if t.name == name:
                return t
        raise KeyError(name)

    def target_names(self, kind: str | None = None) -> list[str]:
        return [t.name for t in self.targets if kind is None or t.kind == kind]

    @property
    def animated(self) -> bool:
        return self.settings.animation


# ----------------------------------------------------------------------------------------------
# planning
# ----------------------------------------------------------------------------------------------


def _inv_rigid(m: np.ndarray) -> np.ndarray:
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, m[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _split_scale(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Similarity matrices ``[s R | t]`` -> (rigid ``[R | t]``, s)."""
    s = np.cbrt(np.linalg.det(m[..., :3, :3]))
    rigid = m.copy()
    rigid[..., :3, :3] = m[..., :3, :3] / s[..., None, None]
    return rigid, s


def _identity_only(model, identity: Params) -> Params:
    p = identity.resolved(model)
    return Params(shape=p.shape, skeleton=p.skeleton, skeletal_attributes=p.skeletal_attributes).resolved(model)


def rest_skeleton(model, identity: Params) -> RestSkeleton:
    """The shaped rest skeleton (FK of the identity at zero pose, no global transform)."""
    ident = _identity_only(model, identity)
    rigid, s = _split_scale(model.rest_joint_matrices_for(ident))
    J = model.num_joints
    bones = plan_bones(model)
    index = {n: i for i, n in enumerate(model.joint_names)}
    sites = {n: i for i, n in enumerate(model.end_site_names)}
    lengths = np.empty(J)
    for j, b in enumerate(bones):
        if b.length_from in index:  # a child joint: its shaped offset along the bone
            c = index[b.length_from]
            local = _inv_rigid(rigid[j]) @ np.append(rigid[c, :3, 3], 1.0)
            lengths[j] = float(local[1])
        elif b.length_from in sites:  # an end site scales with its joint
            lengths[j] = float(model.end_site_offsets[sites[b.length_from], 1] * s[j])
        else:
            lengths[j] = b.length * s[j]
    lengths = np.maximum(lengths, 1e-3)
    return RestSkeleton(
        names=tuple(model.joint_names),
        parents=np.asarray(model.joint_parents, dtype=np.int64),
        matrices=rigid,
        lengths=lengths,
        scales=s,
    )


def _sparse(dense: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    keep = np.nonzero(np.abs(dense).max(axis=1) > threshold)[0]
    return keep.astype(np.int32), np.ascontiguousarray(dense[keep], dtype=np.float32)


def _frame_params(model, identity: Params, sample: Params) -> Params:
    """The identity with one frame's pose, global transform and expressions."""
    ident = _identity_only(model, identity)
    s = sample.resolved(model)
    return Params(
        shape=ident.shape,
        skeleton=ident.skeleton,
        skeletal_attributes=ident.skeletal_attributes,
        expression=s.expression,
        pose=s.pose,
        global_rotation=s.global_rotation,
        global_translation=s.global_translation,
    )


def _basis_transforms(skeleton: RestSkeleton, posed_rigid: np.ndarray) -> np.ndarray:
    """Per joint the pose relative to its rest, in the joint's rest frame (Blender's matrix_basis):
    ``(E_p⁻¹ E_j)⁻¹ (P_p⁻¹ P_j)``; roots ``E_j⁻¹ P_j``."""
    parents = skeleton.parents
    rel_posed = posed_rigid.copy()
    has = parents >= 0
    rel_posed[has] = _inv_rigid(posed_rigid[parents[has]]) @ posed_rigid[has]
    return _inv_rigid(skeleton.local_matrices()) @ rel_posed


def plan_lbs(plan: ExportPlan, frame_index: int, weights: np.ndarray | None = None) -> np.ndarray:
    """What a standard LBS reader computes from the plan at a frame: (V, 3) float64 world vertices.

    ``x = bind + Σ weight·target``, skinned with the posed joints ``P`` and the rest ``E``
    (``Σ w P E⁻¹ x``). Used by the unit tests to prove the plan without Blender."""
    sk = plan.skeleton
    w = plan.weights[frame_index] if weights is None else weights
    x = plan.bind_vertices.astype(np.float64).copy()
    for t, wt in zip(plan.targets, w):
        if wt != 0.0:
            x[t.indices] += wt * t.deltas.astype(np.float64)
    posed = posed_from_basis(sk, plan.rotations[frame_index], plan.locations[frame_index])
    a = (posed @ _inv_rigid(sk.matrices))[:, :3, :]
    m = SkinSlots(plan.skin_indices, plan.skin_weights).blend(a.reshape(-1, 12).astype(np.float32))
    m = m.astype(np.float64).reshape(-1, 3, 4)
    return np.einsum("vij,vj->vi", m[:, :, :3], x) + m[:, :, 3]


def posed_from_basis(skeleton: RestSkeleton, rotations: np.ndarray, locations: np.ndarray) -> np.ndarray:
    """World rigid matrices (J, 4, 4) of the posed export skeleton from basis rotations/locations."""
    J = len(skeleton.names)
    basis = np.tile(np.eye(4), (J, 1, 1))
    basis[:, :3, :3] = quat_xyzw_to_matrix(rotations)
    basis[:, :3, 3] = locations
    local = skeleton.local_matrices() @ basis
    out = np.empty_like(local)
    for j in range(J):  # parents precede children
        p = int(skeleton.parents[j])
        out[j] = local[j] if p < 0 else out[p] @ local[j]
    return out


def _skin_arrays(skin: list[tuple[np.ndarray, np.ndarray]], n: int, width: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint (vertices, weights) lists -> (n, width) index / weight arrays, heaviest first."""
    J = len(skin)
    dense = np.zeros((n, J), dtype=np.float64)
    for j, (v, w) in enumerate(skin):
        dense[np.asarray(v, dtype=np.int64), j] = w
    order = np.argsort(-dense, axis=1, kind="stable")[:, :width]
    weights = np.take_along_axis(dense, order, axis=1)
    order[weights == 0] = 0
    return order.astype(np.int64), weights.astype(np.float32)


def plan_export(
    model,
    identity: Params,
    samples: Sequence[FrameSample],
    settings: ExportSettings,
    name: str = "ATLAS",
    correctives_on: bool = True,
    lod: str = "",
) -> ExportPlan:
    """Plan an export copy: rest skeleton, bind mesh, morph targets and per-frame channels.

    ``samples``: one frame for a static export, the sampled range for an animation (ascending).
    ``correctives_on``: whether pose correctives are part of the exported body (the caller resolves
    ``settings.correctives``; a model without correctives is always off). ``lod``: a level of detail
    of the model ("" = the full mesh): its vertices are the barycentric map of the full ones, so the
    bind mesh, every morph target and each frame's target vertices are the mapped full-resolution
    ones (exact: the map is linear), skinned with the LOD's blended weights (``core.lod``)."""
    if not samples:
        raise ExportError("nothing to export: no frames sampled")
    frames = [int(s.frame) for s in samples]
    if any(b <= a for a, b in pairwise(frames)):
        raise ExportError("sampled frames must be strictly ascending")
    ident = _identity_only(model, identity)
    corr = bool(correctives_on and model.has_correctives)
    skel = rest_skeleton(model, ident)
    surface = lod_mesh(model, lod)
    mapped = surface.index is not None

    def to_mesh(x: np.ndarray) -> np.ndarray:  # full-resolution per-vertex data -> the exported mesh
        return surface.map(np.asarray(x, dtype=np.float64)) if mapped else np.asarray(x, dtype=np.float64)

    V = surface.num_vertices
    if mapped:
        skin_indices, skin_weights = _skin_arrays(surface.skin, V, model.skin_indices.shape[1])
    else:
        skin_indices = np.asarray(model.skin_indices, dtype=np.int64)
        skin_weights = np.asarray(model.skin_weights, dtype=np.float32)
    full_slots = SkinSlots(model.skin_indices, model.skin_weights)
    slots = SkinSlots(skin_indices, skin_weights)
    # (V, 1) blended per-joint scale of the full mesh: maps rest-space deltas into the bind space
    sigma = full_slots.blend(skel.scales[:, None].astype(np.float32)).astype(np.float64)
    bind = to_mesh(model.forward(ident, correctives=False).vertices)
    layout = param_layout(model)
    taken = {BASIS_KEY, CORRECTIVE_TARGET}
    targets: list[MorphTarget] = []
    expr_names = unique_names(layout.expression_names, taken, "expr_")
    expr_targets: list[int] = []  # target index of each expression (or -1)
    if settings.expressions:
        for m, nm in enumerate(expr_names):
            verts, d = model.expression_delta(m)
            expr_targets.append(len(targets))
            if mapped:
                dense = np.zeros((model.num_vertices, 3))
                dense[verts] = sigma[verts] * d
                idx, dd = _sparse(to_mesh(dense), 0.0)
                targets.append(MorphTarget(nm, "expression", m, idx, dd))
                continue
            order = np.argsort(verts, kind="stable")
            verts, d = np.asarray(verts)[order], np.asarray(d)[order]
            targets.append(
                MorphTarget(
                    nm, "expression", m, verts.astype(np.int32), (sigma[verts] * d).astype(np.float32, copy=False)
                )
            )
    else:
        expr_targets = [-1] * model.num_expression
    expr_dense = None
    if settings.shape_targets:
        for n, nm in enumerate(unique_names(layout.shape_names, taken, "shape_")):
            idx, d = _sparse(to_mesh(sigma * model.shape_basis[n].astype(np.float64)), settings.threshold)
            targets.append(MorphTarget(nm, "shape", n, idx, d))
    num_fixed = len(targets)

    frame_params: list[Params] = []
    rotations = np.empty((len(samples), model.num_joints, 4))
    locations = np.empty((len(samples), model.num_joints, 3))
    corr_offsets: list[np.ndarray | None] = []
    fixed_weights = np.zeros((len(samples), num_fixed))
    max_comp = 0.0
    max_err = 0.0
    inv_rest = _inv_rigid(skel.matrices)
    for i, sample in enumerate(samples):
        p = _frame_params(model, ident, sample.params)
        frame_params.append(p)
        out = model.forward(p, correctives=corr)
        posed, _ = _split_scale(out.joint_matrices)
        basis = _basis_transforms(skel, posed)
        rotations[i] = matrix_to_quat_xyzw(basis[:, :3, :3])
        locations[i] = basis[:, :3, 3]
        locations[i, skel.parents >= 0] = 0.0  # non-roots: only float noise (lengths are in the rest)
        if i and np.any(np.einsum("jc,jc->j", rotations[i], rotations[i - 1]) < 0):  # shortest interpolation
            flip = np.einsum("jc,jc->j", rotations[i], rotations[i - 1]) < 0
            rotations[i, flip] *= -1.0
        x = bind.copy()
        for m, t in enumerate(expr_targets):
            if t >= 0 and p.expression[m] != 0.0:
                fixed_weights[i, t] = p.expression[m]
                tg = targets[t]
                x[tg.indices] += p.expression[m] * tg.deltas.astype(np.float64)
        # the file's skinning transform per vertex: Σ w P E⁻¹ (P rebuilt from the written quaternions)
        a = (posed_from_basis(skel, rotations[i], locations[i]) @ inv_rest)[:, :3, :]
        blend = slots.blend(a.reshape(-1, 12).astype(np.float64)).reshape(-1, 3, 4)
        if settings.exact:
            # the bind-space vertex whose LBS with the exported skeleton equals the model's vertex
            rhs = to_mesh(out.vertices) - blend[:, :, 3]
            target = np.linalg.solve(blend[:, :, :3], rhs[..., None])[..., 0]
            c = target - x
            if corr and out.correctives is not None:
                max_comp = max(max_comp, float(np.abs(c - to_mesh(sigma * out.correctives)).max()))
            else:
                max_comp = max(max_comp, float(np.abs(c).max()))
        else:
            cf = (
                sigma * out.correctives if (corr and out.correctives is not None) else np.zeros((model.num_vertices, 3))
            )
            if not settings.expressions:  # expressions have no targets: fold them in (rest-space mapping)
                if expr_dense is None:
                    expr_dense = [model.expression_delta(m) for m in range(model.num_expression)]
                for m, (verts, d) in enumerate(expr_dense):
                    if p.expression[m] != 0.0:
                        cf[verts] += sigma[verts] * p.expression[m] * d
            c = to_mesh(cf)
        c[np.abs(c).max(axis=1) <= settings.threshold] = 0.0
        corr_offsets.append(c if np.any(c) else None)
        # self-check: what a reader computes from the written (float32) data vs the model
        xf = x + c.astype(np.float32)
        pred = np.einsum("vij,vj->vi", blend[:, :, :3], xf) + blend[:, :, 3]
        max_err = max(max_err, float(np.abs(pred - to_mesh(out.vertices)).max()))

    schedule: BakeSchedule | None = None
    corr_targets: list[MorphTarget] = []
    if not settings.animation:
        if len(samples) != 1:
            raise ExportError("a static export samples exactly one frame")
        if corr_offsets[0] is not None:
            idx, d = _sparse(corr_offsets[0], 0.0)
            corr_targets.append(MorphTarget(CORRECTIVE_TARGET, "corrective", -1, idx, d))
        corr_weights = np.ones((1, len(corr_targets)))
    else:
        assigner = KeyAssigner()
        for f, c in zip(frames, corr_offsets):
            _key, new = assigner.add(f, c)
            if new and c is not None:  # (a new key always has offsets)
                idx, d = _sparse(c, 0.0)
                nm = f"{CORRECTIVE_TARGET_PREFIX}{f:05d}" if f >= 0 else f"{CORRECTIVE_TARGET_PREFIX}m{-f:05d}"
                corr_targets.append(MorphTarget(nm, "corrective", -1, idx, d))
        schedule = assigner.schedule
        corr_weights = schedule.weights()
    targets += corr_targets
    weights = np.concatenate([fixed_weights, corr_weights], axis=1)
    plan = ExportPlan(
        name=name,
        settings=settings,
        identity=ident,
        skeleton=skel,
        bind_vertices=bind.astype(np.float32),
        skin_indices=skin_indices,
        skin_weights=skin_weights,
        targets=targets,
        frames=frames,
        frame_params=frame_params,
        rotations=rotations,
        locations=locations,
        weights=weights,
        correctives_on=corr,
        schedule=schedule,
        max_compensation=max_comp,
        surface=surface,
    )
    plan.max_plan_error = max_err
    plan.info = {
        "scales_baked": (float(skel.scales.min()), float(skel.scales.max())),
        "targets": {k: len(plan.target_names(k)) for k in ("expression", "shape", "corrective")},
        "target_entries": int(sum(t.indices.size for t in targets)),
    }
    return plan


def check_identity_constant(model, samples: Sequence[FrameSample], atol: float = 1e-6) -> bool:
    """True if every sample has the same identity (skeleton, attributes, shape) as the first."""
    if not samples:
        return True
    first = samples[0].params.resolved(model)
    for s in samples[1:]:
        p = s.params.resolved(model)
        for a, b in ((p.shape, first.shape), (p.skeleton, first.skeleton)):
            if not np.allclose(a, b, atol=atol):
                return False
        if not np.allclose(p.skeletal_attributes, first.skeletal_attributes, atol=atol):
            return False
    return True


def validate_samples(model, samples: Sequence[FrameSample]) -> None:
    """Every sampled frame's parameters fit the model and are finite (``ParamsError`` naming the frame)."""
    for s in samples:
        try:
            s.params.resolved(model)
        except ParamsError as exc:
            raise ParamsError(f"frame {s.frame}: {exc}", field=exc.field) from None
