"""Character operators: create, presets, random identity, resets, pose presets, driver repair."""

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from .. import api, character
from ..core.errors import AtlasError
from ..core.kinds import IDENTITY_GROUPS, PARAM_GROUPS, ParamGroup, PosePreset
from .base import AtlasOperatorMixin


def _rig_poll(context) -> bool:
    return character.active_rig(context) is not None


class ATLAS_OT_add_human(AtlasOperatorMixin, bpy.types.Operator):
    """Add an ATLAS human (armature + body mesh with shape keys and drivers)"""

    bl_idname = "atlas.add_human"
    bl_label = "Add ATLAS Human"
    bl_options = {"REGISTER", "UNDO"}

    preset: StringProperty(name="Preset", default="", description="Preset name (empty = mean body)")
    use_random: BoolProperty(name="Random", default=False, description="Draw a random identity")
    seed: IntProperty(name="Seed", default=0, min=0)
    model_path: StringProperty(
        name="Model File", subtype="FILE_PATH", default="", description="ATLAS model file (empty = the built-in body)"
    )
    lod: StringProperty(name="Level of Detail", default="", description="LOD of the body mesh (empty = full)")
    use_scene_settings: BoolProperty(
        name="Use Panel Settings",
        default=False,
        options={"SKIP_SAVE", "HIDDEN"},
        description="Take preset/random/seed/model from the Create panel",
    )

    def run(self, context):
        if self.use_scene_settings:
            s = context.scene.atlas
            self.model_path = s.model_path
            self.use_random = s.use_random
            self.seed = s.seed
            self.preset = "" if s.preset in ("", "NONE") else s.preset
            self.lod = "" if s.lod in ("", "FULL") else s.lod
            self.use_scene_settings = False
        rig = api.create_human(
            context,
            preset=self.preset or None,
            model=self.model_path or None,
            seed=self.seed if self.use_random else None,
            lod=self.lod or None,
        )
        what = f"seed {self.seed}" if self.use_random else (f"preset '{self.preset}'" if self.preset else "mean body")
        self.report({"INFO"}, f"Added '{rig.name}' ({what})")
        return {"FINISHED"}


class ATLAS_OT_apply_preset(AtlasOperatorMixin, bpy.types.Operator):
    """Give the active character a preset identity (skeleton and shape; pose and expression kept)"""

    bl_idname = "atlas.apply_preset"
    bl_label = "Apply Preset"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Preset")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        rig = character.active_rig(context)
        if self.name in ("", "NONE"):
            api.reset_params(rig, IDENTITY_GROUPS)  # the mean body
        else:
            api.apply_preset(rig, self.name)
        return {"FINISHED"}


class ATLAS_OT_randomize(AtlasOperatorMixin, bpy.types.Operator):
    """Draw a random identity (skeleton and shape latents) from the model prior"""

    bl_idname = "atlas.randomize"
    bl_label = "Random Identity"
    bl_options = {"REGISTER", "UNDO"}

    seed: IntProperty(name="Seed", default=0, min=0)
    temperature: bpy.props.FloatProperty(
        name="Variety", default=1.0, min=0.0, soft_max=2.0, description="Scale of the prior's standard deviation"
    )

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        api.randomize(character.active_rig(context), self.seed, self.temperature)
        return {"FINISHED"}


RESET_ITEMS = [
    ("SHAPE", "Body Shape", "Surface shape coefficients"),
    ("EXPRESSION", "Expressions", "All expressions"),
    ("EXPRESSION_GROUP", "Expression Group", "Expressions of one group"),
    ("SKELETON", "Skeleton Latents", "Skeleton latent coefficients"),
    ("ATTRIBUTES", "Attributes", "All direct skeletal attributes"),
    ("ATTRIBUTE_GROUP", "Attribute Group", "Direct skeletal attributes of one region"),
    ("POSE", "Pose", "Joint rotations"),
    ("TRANSFORM", "Transform", "Global rotation and translation"),
    ("ALL", "Everything", "All parameters, pose and transform"),
]


#: operator item -> (parameter groups, limited to the group named by the operator's ``name``)
RESET_GROUPS = {
    "SHAPE": ((ParamGroup.SHAPE,), False),
    "EXPRESSION": ((ParamGroup.EXPRESSION,), False),
    "EXPRESSION_GROUP": ((ParamGroup.EXPRESSION,), True),
    "SKELETON": ((ParamGroup.SKELETON,), False),
    "ATTRIBUTES": ((ParamGroup.ATTRIBUTES,), False),
    "ATTRIBUTE_GROUP": ((ParamGroup.ATTRIBUTES,), True),
    "POSE": ((ParamGroup.POSE,), False),
    "TRANSFORM": ((ParamGroup.TRANSFORM,), False),
    "ALL": (PARAM_GROUPS, False),
}


class ATLAS_OT_reset_params(AtlasOperatorMixin, bpy.types.Operator):
    """Reset a group of parameters of the active character to zero"""

    bl_idname = "atlas.reset_params"
    bl_label = "Reset"
    bl_options = {"REGISTER", "UNDO"}

    group: EnumProperty(name="Group", items=RESET_ITEMS, default="SHAPE")
    name: StringProperty(name="Group Name", default="", description="Attribute or expression group name")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    @classmethod
    def description(cls, context, properties):
        label = {k: n for k, n, _ in RESET_ITEMS}.get(properties.group, "")
        extra = f" '{properties.name}'" if properties.name else ""
        return f"Reset {label.lower()}{extra} to zero"

    def run(self, context):
        groups, per_group = RESET_GROUPS[self.group]
        api.reset_params(character.active_rig(context), groups, self.name if per_group else "")
        return {"FINISHED"}


POSE_ITEMS = [
    (PosePreset.REST, "Rest", "Every joint rotation zero: the model's template pose"),
    (PosePreset.A_POSE, "A-Pose", "Straight arms 45° below horizontal"),
    (PosePreset.T_POSE, "T-Pose", "Straight horizontal arms"),
    (PosePreset.DEMO, "Demo", "A relaxed stance for previews"),
]


class ATLAS_OT_pose_preset(AtlasOperatorMixin, bpy.types.Operator):
    """Pose the active character (computed on its current skeleton)"""

    bl_idname = "atlas.pose_preset"
    bl_label = "Pose Preset"
    bl_options = {"REGISTER", "UNDO"}

    kind: EnumProperty(name="Pose", items=POSE_ITEMS, default=PosePreset.T_POSE)

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    @classmethod
    def description(cls, context, properties):
        return {k: d for k, _, d in POSE_ITEMS}.get(properties.kind, "")

    def run(self, context):
        rig = character.active_rig(context)
        p = api.get_params(rig)
        p.pose = api.pose_preset(rig, self.kind)
        api.set_params(rig, p, transform=False)
        return {"FINISHED"}


class ATLAS_OT_clear_pose(AtlasOperatorMixin, bpy.types.Operator):
    """Zero pose: clear every joint rotation and the global rotation/translation"""

    bl_idname = "atlas.clear_pose"
    bl_label = "Zero Pose"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        api.reset_params(character.active_rig(context), ("pose", "transform"))
        return {"FINISHED"}


class ATLAS_OT_rebuild_drivers(AtlasOperatorMixin, bpy.types.Operator):
    """Recreate the active character's drivers from its model (repairs deleted or edited drivers)"""

    bl_idname = "atlas.rebuild_drivers"
    bl_label = "Rebuild Drivers"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        n = api.rebuild_drivers(character.active_rig(context))
        self.report({"INFO"}, f"Rebuilt {n} drivers")
        return {"FINISHED"}


class ATLAS_OT_repair_character(AtlasOperatorMixin, bpy.types.Operator):
    """Rebuild what is missing or wrong on the active character (body pointer, Armature modifier,
    shape keys and drivers, corrective helper)"""

    bl_idname = "atlas.repair_character"
    bl_label = "Repair Character"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        fixed = api.repair_character(character.active_rig(context))
        self.report({"INFO"}, f"Repaired: {', '.join(fixed)}" if fixed else "Nothing to repair")
        return {"FINISHED"}


class ATLAS_OT_select_character(AtlasOperatorMixin, bpy.types.Operator):
    """Make the character's armature the active object"""

    bl_idname = "atlas.select_character"
    bl_label = "Select Character"
    bl_options = {"REGISTER", "UNDO"}

    name: StringProperty(name="Armature")

    def run(self, context):
        rig = bpy.data.objects.get(self.name)
        if not character.is_rig(rig):
            raise AtlasError(f"'{self.name}' is not an ATLAS character")
        for o in context.view_layer.objects.selected:
            o.select_set(False)
        rig.select_set(True)
        context.view_layer.objects.active = rig
        return {"FINISHED"}


OPERATOR_CLASSES = (
    ATLAS_OT_add_human,
    ATLAS_OT_apply_preset,
    ATLAS_OT_randomize,
    ATLAS_OT_reset_params,
    ATLAS_OT_pose_preset,
    ATLAS_OT_clear_pose,
    ATLAS_OT_rebuild_drivers,
    ATLAS_OT_repair_character,
    ATLAS_OT_select_character,
)
