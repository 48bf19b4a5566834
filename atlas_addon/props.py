"""Typed PropertyGroups: the parameters of a character live on its armature object (``Object.atlas``).

Parameters are collections of float items (Blender vector properties stop at 32 entries), one item
per shape component / expression / skeleton latent / skeletal attribute, named after it, so driver
paths are ``atlas.shape[i].value`` etc. (:data:`atlas_addon.core.driverplan.PARAM_PATHS`). Hard
ranges equal the shape-key slider ranges so a driven key is never clamped; nothing is clamped to
0..1. Editing a value applies that group of the identity at once (the Key's parameter mirror or the
pose-bone channels, :func:`atlas_addon.character.apply_identity`); bulk writes (``api.set_params``)
apply everything once. Animated parameters are applied by :mod:`atlas_addon.drivers.identity`.

Creation settings of the Create panel live on the scene (``Scene.atlas``), never on the WindowManager.
"""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import character
from .core import caches, ranges
from .core import export_plan as _ep
from .core.identity import RIG_VERSION
from .core.kinds import CorrectiveTarget, ParamGroup, Role
from .drivers import identity
from .drivers.correctives import evaluator
from .log import get_logger, log_once
from .rig import hands as hand_pose

_log = get_logger(__name__)


def _applier(group: ParamGroup):
    """Update callback of a parameter slider: apply its group of the identity (never raises)."""

    def update(self, context):
        identity.on_parameter_edit(self.id_data, group)

    return update


class ATLAS_PG_shape_value(bpy.types.PropertyGroup):
    value: FloatProperty(
        name="Value",
        description="Surface shape coefficient (unit variance)",
        default=0.0,
        min=ranges.SHAPE_RANGE[0],
        max=ranges.SHAPE_RANGE[1],
        soft_min=ranges.SHAPE_SOFT_RANGE[0],
        soft_max=ranges.SHAPE_SOFT_RANGE[1],
        precision=3,
        step=10,
        update=_applier(ParamGroup.SHAPE),
    )


class ATLAS_PG_expression_value(bpy.types.PropertyGroup):
    value: FloatProperty(
        name="Value",
        description="Expression weight (0 = neutral, 1 = full)",
        default=0.0,
        min=ranges.EXPRESSION_RANGE[0],
        max=ranges.EXPRESSION_RANGE[1],
        soft_min=ranges.EXPRESSION_RANGE[0],
        soft_max=ranges.EXPRESSION_RANGE[1],
        precision=3,
        step=5,
        update=_applier(ParamGroup.EXPRESSION),
    )


class ATLAS_PG_latent_value(bpy.types.PropertyGroup):
    value: FloatProperty(
        name="Value",
        description="Skeleton latent coefficient (unit variance)",
        default=0.0,
        min=ranges.LATENT_RANGE[0],
        max=ranges.LATENT_RANGE[1],
        soft_min=ranges.LATENT_SOFT_RANGE[0],
        soft_max=ranges.LATENT_SOFT_RANGE[1],
        precision=3,
        step=10,
        update=_applier(ParamGroup.SKELETON),
    )


class ATLAS_PG_attribute_value(bpy.types.PropertyGroup):
    value: FloatProperty(
        name="Value",
        description="Direct skeletal attribute offset: length attributes are fractions of the "
        "rest bone (0.1 = 10% longer), scale attributes log2 units (1 = twice as large)",
        default=0.0,
        min=ranges.ATTRIBUTE_RANGE[0],
        max=ranges.ATTRIBUTE_RANGE[1],
        soft_min=ranges.ATTRIBUTE_SOFT_RANGE[0],
        soft_max=ranges.ATTRIBUTE_SOFT_RANGE[1],
        precision=3,
        step=1,
        update=_applier(ParamGroup.ATTRIBUTES),
    )
    group: StringProperty(name="Group", description="Body region of the attribute")
    kind: StringProperty(name="Kind", description="'length' or 'scale'")


class ATLAS_PG_ui_group(bpy.types.PropertyGroup):
    expanded: BoolProperty(name="Expanded", default=False)


# ------------------------------------------------------------------------------------ artist controls
# Measurement targets, hand-pose basis sliders and the level-of-detail switch (issue 14). The
# sliders write the finger bones (rig.hands), so the hand pose itself is keyable on the bones.


class ATLAS_PG_measure_target(bpy.types.PropertyGroup):
    """One measurement target of a character (``name`` = the measurement key, e.g. "waist")."""

    use: BoolProperty(name="Target", default=False, description="Solve to this measurement")
    value: FloatProperty(
        name="Target (cm)",
        description="Target value in centimetres",
        default=0.0,
        min=0.0,
        max=400.0,
        soft_min=10.0,
        soft_max=250.0,
        precision=1,
        step=50,
        options=set(),  # a target is a setting, not animation
    )


def _on_hand(side: str):
    def update(self, context):
        rig = self.id_data
        if rig is None or hand_pose.GUARD:
            return
        try:
            hand_pose.apply_sliders(rig, side, context)
        except Exception as exc:  # noqa: BLE001 - a property update must never raise into Blender
            log_once(_log, f"hand:{rig.name}:{exc}", f"ATLAS: hand pose of '{rig.name}' failed: {exc}")

    return update


def _hand_value(side: str):
    return FloatProperty(
        name="Value",
        description=f"{side.title()} hand-pose basis coefficient (standard deviations of the training poses); "
        "writes the finger bones, key them to animate",
        default=0.0,
        min=-5.0,
        max=5.0,
        soft_min=-3.0,
        soft_max=3.0,
        precision=2,
        step=10,
        options=set(),  # the bones carry the (keyable) pose; the sliders are how it is set
        update=_on_hand(side),
    )


class ATLAS_PG_hand_left_value(bpy.types.PropertyGroup):
    value: _hand_value("left")


class ATLAS_PG_hand_right_value(bpy.types.PropertyGroup):
    value: _hand_value("right")


def _on_corrective_target(self, context):
    evaluator.set_target(self.id_data, self.corrective_target)


def _on_correctives(self, context):
    character.apply_corrective_flag(self.id_data)


ROLE_ITEMS = [
    (Role.NONE, "None", "Not part of an ATLAS character"),
    (Role.RIG, "Rig", "The armature of an ATLAS character (holds its parameters)"),
    (Role.BODY, "Body", "The body mesh of an ATLAS character"),
    (Role.HELPER, "Helper", "Hidden mesh holding an ATLAS character's live corrective offsets"),
    (Role.STAGE, "Identity Stage", "Hidden object sharing an ATLAS body's mesh: blends its shape keys"),
]


# ---------------------------------------------------------------------- single-image fitting (issue 12)
class ATLAS_PG_fit_settings(bpy.types.PropertyGroup):
    """Fit-panel inputs (on the scene, like the Create-panel settings)."""

    image_path: StringProperty(name="Image", subtype="FILE_PATH", description="Photo of one person")
    mask_path: StringProperty(
        name="Mask",
        subtype="FILE_PATH",
        description="Optional person mask (PNG/EXR, person = non-zero, same size as the image); "
        "empty = the detector's mask, or none",
    )
    keypoints_path: StringProperty(
        name="Keypoints",
        subtype="FILE_PATH",
        description="Optional keypoints JSON (COCO-17, OpenPose BODY_25, BlazePose-33); empty = run the "
        "optional MediaPipe detector",
    )
    estimate_focal: BoolProperty(
        name="Estimate Focal Length", default=True, description="Estimate the focal length over a small grid"
    )
    focal_mm: FloatProperty(
        name="Focal Length",
        default=50.0,
        min=1.0,
        max=1000.0,
        unit="CAMERA",
        description="Lens focal length on a 36 mm sensor (spanning the image's larger side)",
    )


class ATLAS_PG_fit_result(bpy.types.PropertyGroup):
    """Figures of a character's last fit (shown in the Fit panel)."""

    has_fit: BoolProperty(name="Has Fit", default=False)
    image_path: StringProperty(name="Image", subtype="FILE_PATH")
    keypoint_error_px: FloatProperty(name="Keypoint Error", description="Mean keypoint error (px)")
    mask_iou: FloatProperty(name="Mask IoU", default=-1.0, description="IoU of rendered and target mask (-1 = none)")
    seconds: FloatProperty(name="Seconds", description="Fit time")
    focal_px: FloatProperty(name="Focal (px)")
    width: IntProperty(name="Width")
    height: IntProperty(name="Height")
    camera: PointerProperty(type=bpy.types.Object, name="Camera", description="The camera matching the photo")


class ATLAS_PG_character(bpy.types.PropertyGroup):
    role: EnumProperty(name="Role", items=ROLE_ITEMS, default=Role.NONE)
    model_path: StringProperty(
        name="Model File",
        subtype="FILE_PATH",
        description="ATLAS model file (.npz) of this character; empty = the built-in body",
    )
    model_name: StringProperty(name="Model", description="Name of the model the character was built from")
    fingerprint: StringProperty(name="Fingerprint", description="Rig fingerprint of the model at build time")
    shape: CollectionProperty(type=ATLAS_PG_shape_value)
    expression: CollectionProperty(type=ATLAS_PG_expression_value)
    skeleton: CollectionProperty(type=ATLAS_PG_latent_value)
    attributes: CollectionProperty(type=ATLAS_PG_attribute_value)
    correctives: BoolProperty(
        name="Pose Correctives",
        default=True,
        update=_on_correctives,
        description="Apply the model's pose-corrective shapes",
    )
    has_correctives: BoolProperty(name="Has Correctives", default=False, description="The model ships pose correctives")
    corrective_target: EnumProperty(
        name="Corrective Target",
        default=CorrectiveTarget.NODES,
        update=_on_corrective_target,
        items=[
            (
                CorrectiveTarget.NODES,
                "Geometry Nodes",
                "Fast: offsets in a hidden helper mesh, added by the body's first modifier (+0.1 ms per update)",
            ),
            (
                CorrectiveTarget.SHAPE_KEY,
                "Shape Key",
                (
                    "Rewrite the body's ATLAS_corrective shape key (Blender re-copies every "
                    "shape key on each update: slower, but visible to tools that read keys)"
                ),
            ),
        ],
        description="Where the live pose correctives are written",
    )
    identity_stage: PointerProperty(
        type=bpy.types.Object,
        name="Identity Stage",
        description="Hidden object sharing the body's mesh: its shape keys are blended there, once per "
        "identity change, and the body reads the result (Geometry Nodes)",
    )
    rig_version: IntProperty(
        name="Rig Version",
        default=1,
        min=1,
        description=f"Layout of the character's rig ({RIG_VERSION} = this add-on's; older characters are "
        "migrated when their file is loaded)",
    )
    corrective_helper: PointerProperty(
        type=bpy.types.Object,
        name="Corrective Helper",
        description="Hidden mesh holding the live corrective offsets (read by the body's Geometry Nodes modifier)",
    )
    correctives_baked: BoolProperty(
        name="Correctives Baked",
        default=False,
        description="Pose correctives are baked into keyframed shape keys; the live "
        "evaluator is paused for this character until the bake is cleared",
    )
    body: PointerProperty(type=bpy.types.Object, name="Body", description="The character's body mesh")
    preset: StringProperty(name="Preset", description="Last preset applied")
    seed: IntProperty(name="Seed", default=0, description="Seed of the last random identity")
    fit: PointerProperty(type=ATLAS_PG_fit_result)  # single-image fitting (issue 12)
    show_all_shapes: BoolProperty(name="Show All", default=False, description="Show every surface shape slider")
    attribute_groups_ui: CollectionProperty(type=ATLAS_PG_ui_group)
    expression_groups_ui: CollectionProperty(type=ATLAS_PG_ui_group)
    # --- artist controls (issue 14; classes below): measurement targets, hand basis, level of detail
    measure_targets: CollectionProperty(type=ATLAS_PG_measure_target)
    measure_hold: EnumProperty(
        name="Keep",
        items=[
            ("NONE", "Nothing", "Only the parameters are kept close to the current identity"),
            ("GIRTHS", "Other Girths", "Untargeted girths keep their current values"),
            ("ALL", "All Others", "Every untargeted measurement keeps its current value"),
        ],
        default="NONE",
        description="What else the solver keeps when it meets the targets",
    )
    measure_report: StringProperty(name="Last Solve", description="Result of the last solve to targets")
    hand_left: CollectionProperty(type=ATLAS_PG_hand_left_value)
    hand_right: CollectionProperty(type=ATLAS_PG_hand_right_value)
    show_hand_basis: BoolProperty(name="Basis Sliders", default=False, description="Show the hand-pose basis sliders")
    lod: StringProperty(
        name="Level of Detail",
        default="",
        description="The body mesh's level of detail (empty = the full model mesh; see api.set_lod)",
    )


# Blender requires a reference to dynamic enum items for as long as they are shown
_PRESET_ITEMS = caches.cache(
    "preset_enum_items", caches.Lifetime.BLEND, "Create panel preset items by model path ('//' is per file)"
)


def _preset_items(self, context):
    path = self.model_path
    items = _PRESET_ITEMS.get(path)
    if items is None:
        names = character.preset_names_for(path)
        # the model's first preset comes first (the enum default): a realistic body, not the
        # androgynous mean; the mean body stays available
        items = [(n, n.replace("_", " ").title(), f"Preset '{n}'") for n in names]
        items.append(("NONE", "Mean Body", "The model's mean body (all parameters zero)"))
        _PRESET_ITEMS[path] = items
    return items


def clear_preset_cache() -> None:
    _PRESET_ITEMS.clear()
    _LOD_ITEMS.clear()


_LOD_ITEMS = caches.cache(
    "lod_enum_items", caches.Lifetime.BLEND, "Create panel level-of-detail items by model path ('//' is per file)"
)


def _lod_items(self, context):
    path = self.model_path
    items = _LOD_ITEMS.get(path)
    if items is None:
        items = [("FULL", "Full", "The model's full mesh")]
        items += [(n, n.replace("_", " ").title(), f"Level of detail '{n}'") for n in character.lod_names_for(path)]
        _LOD_ITEMS[path] = items
    return items


def _on_scene_model_path(self, context):
    clear_preset_cache()


_EXPORT_PRESET_ITEMS: dict[str, list] = {}


def export_preset_items(self, context):
    """Export presets that apply to ``self.format`` (the format's default first)."""
    fmt = getattr(self, "format", "FBX")
    items = _EXPORT_PRESET_ITEMS.get(fmt)
    if items is None:
        names = [n for n, p in _ep.PRESETS.items() if fmt in p.formats]
        names.sort(key=lambda n: n != _ep.default_preset(fmt))
        items = [(n, _ep.PRESETS[n].label, _ep.PRESETS[n].description) for n in names]
        _EXPORT_PRESET_ITEMS[fmt] = items  # keep references alive (Blender requires it for dynamic enums)
    return items


EXPORT_FORMAT_ITEMS = [
    ("FBX", "FBX", "Autodesk FBX (.fbx): Unity, Unreal, Maya, MotionBuilder"),
    ("GLTF", "glTF", "glTF 2.0 binary (.glb): web viewers, Godot, Babylon, three.js"),
    ("USD", "USD", "Universal Scene Description (.usdc): render and DCC pipelines"),
]
EXPORT_CORRECTIVE_ITEMS = [
    ("AUTO", "As Shown", "Pose correctives as the character shows them (its live switch)"),
    ("ON", "On", "Always include the pose correctives"),
    ("OFF", "Off", "Plain skinning, no pose correctives"),
]


class ExportSettingsProps:
    """The export settings shared by the N-panel (:class:`ATLAS_PG_export`, per scene) and the
    File › Export operator (``atlas.export_character``): one definition, so they cannot drift."""

    format: EnumProperty(name="Format", items=EXPORT_FORMAT_ITEMS, default="FBX")
    preset: EnumProperty(name="Preset", items=export_preset_items, description="Target pipeline (axes, units, options)")
    animation: BoolProperty(
        name="Animation", default=False, description="Export a frame range (else the current frame)"
    )
    use_scene_range: BoolProperty(name="Scene Range", default=True, description="Use the scene's frame range")
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=250)
    frame_step: IntProperty(name="Step", default=1, min=1)
    correctives: EnumProperty(name="Pose Correctives", items=EXPORT_CORRECTIVE_ITEMS, default="AUTO")
    exact: BoolProperty(
        name="Exact Skinning",
        default=True,
        description="Fold the skinning difference into the corrective targets so every exported frame "
        "equals the character (off: plain skinning of the shaped bind mesh)",
    )
    expressions: BoolProperty(name="Expressions", default=True, description="Expressions as named morph targets")
    shape_targets: BoolProperty(
        name="Shape Targets", default=False, description="Also the surface shape components as morph targets"
    )
    usd_points: BoolProperty(
        name="Points Cache",
        default=False,
        description="USD: time-sampled mesh points (an exact geometry cache) instead of a skeleton",
    )


#: the shared settings besides ``preset`` (whose items depend on ``format``: copied after it)
EXPORT_SETTING_NAMES = (
    "format",
    "animation",
    "use_scene_range",
    "frame_start",
    "frame_end",
    "frame_step",
    "correctives",
    "exact",
    "expressions",
    "shape_targets",
    "usd_points",
)


class ATLAS_PG_export(ExportSettingsProps, bpy.types.PropertyGroup):
    """Export settings of the N-panel (per scene; the operator has the same properties)."""

    last_path: StringProperty(name="Last Export", subtype="FILE_PATH", description="File of the last export")


class ATLAS_PG_scene(bpy.types.PropertyGroup):
    model_path: StringProperty(
        name="Model File",
        subtype="FILE_PATH",
        update=_on_scene_model_path,
        description="Model file for new characters; empty = the built-in body",
    )
    preset: EnumProperty(name="Preset", items=_preset_items, description="Identity of new characters")
    use_random: BoolProperty(name="Random", default=False, description="Draw a random identity from the model prior")
    seed: IntProperty(name="Seed", default=0, min=0, description="Random seed")
    export: PointerProperty(type=ATLAS_PG_export, name="Export", description="Export settings")

    lod: EnumProperty(name="Detail", items=_lod_items, description="Level of detail of new characters' body mesh")
    hand_amount: FloatProperty(
        name="Amount",
        default=1.0,
        min=0.0,
        max=1.0,
        subtype="FACTOR",
        description="How far the hand-pose buttons move the hand from its current pose to the preset",
    )
    fit: PointerProperty(type=ATLAS_PG_fit_settings)  # single-image fitting (issue 12)


PROPERTY_CLASSES = (
    ATLAS_PG_measure_target,
    ATLAS_PG_hand_left_value,
    ATLAS_PG_hand_right_value,
    ATLAS_PG_shape_value,
    ATLAS_PG_expression_value,
    ATLAS_PG_latent_value,
    ATLAS_PG_attribute_value,
    ATLAS_PG_ui_group,
    ATLAS_PG_fit_settings,  # before the groups that point to them
    ATLAS_PG_fit_result,
    ATLAS_PG_character,
    ATLAS_PG_export,
    ATLAS_PG_scene,
)
