"""Artist-control operators (issue 14): solve to measurement targets, hand poses, level of detail."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from .. import api, character
from ..core import caches
from ..core import hands as core_hands
from ..core.errors import AtlasError
from .base import AtlasOperatorMixin


def _rig_poll(context) -> bool:
    return character.active_rig(context) is not None


class ATLAS_OT_solve_measurements(AtlasOperatorMixin, bpy.types.Operator):
    """Change the active character's skeleton and shape so it meets the ticked measurement targets
    (lengths through the skeleton, girths through the surface shape, inside the model's prior)"""

    bl_idname = "atlas.solve_measurements"
    bl_label = "Solve to Targets"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        rig = character.active_rig(context)
        return rig is not None and any(t.use for t in rig.atlas.measure_targets)

    def run(self, context):
        rig = character.active_rig(context)
        report = api.solve_to_targets(rig)
        if report.all_reached:
            self.report({"INFO"}, report.message())
        else:
            self.report({"WARNING"}, report.message())
        return {"FINISHED"}


class ATLAS_OT_measure_targets_from_current(AtlasOperatorMixin, bpy.types.Operator):
    """Set the measurement target values to the character's current measurements"""

    bl_idname = "atlas.measure_targets_from_current"
    bl_label = "Targets from Current"
    bl_options = {"REGISTER", "UNDO"}

    only_unused: BoolProperty(name="Only Unticked", default=False, description="Keep the ticked targets' values")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        api.targets_from_current(character.active_rig(context), self.only_unused)
        return {"FINISHED"}


SIDE_ITEMS = [("LEFT", "Left", "The left hand"), ("RIGHT", "Right", "The right hand"), ("BOTH", "Both", "Both hands")]
HAND_ITEMS = [(p.upper(), p.title(), f"Hand preset '{p}'") for p in core_hands.PRESETS] + [
    ("MEAN", "Mean", "The hand basis' mean pose (every slider at 0)"),
    ("REST", "Rest", "Every finger joint rotation zero (the model's rest hand)"),
]


def _sides(side: str) -> tuple[str, ...]:
    return ("left", "right") if side == "BOTH" else (side.lower(),)


class ATLAS_OT_hand_pose(AtlasOperatorMixin, bpy.types.Operator):
    """Pose the active character's hand with a preset (blended from the current pose by Amount)"""

    bl_idname = "atlas.hand_pose"
    bl_label = "Hand Pose"
    bl_options = {"REGISTER", "UNDO"}

    side: EnumProperty(name="Hand", items=SIDE_ITEMS, default="BOTH")
    pose: EnumProperty(name="Pose", items=HAND_ITEMS, default="RELAXED")
    amount: FloatProperty(name="Amount", default=1.0, min=0.0, max=1.0, subtype="FACTOR")
    use_scene_amount: BoolProperty(default=False, options={"SKIP_SAVE", "HIDDEN"})
    key: BoolProperty(name="Keyframe", default=False, description="Insert keyframes on the hand's bones")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    @classmethod
    def description(cls, context, properties):
        return {k: d for k, _, d in HAND_ITEMS}.get(properties.pose, "")

    def run(self, context):
        rig = character.active_rig(context)
        if self.use_scene_amount:
            self.amount = context.scene.atlas.hand_amount
            self.use_scene_amount = False
        auto = context.scene.tool_settings.use_keyframe_insert_auto
        model = character.model_for(rig)
        for side in _sides(self.side):
            if self.pose == "MEAN":
                basis = core_hands.hand_basis(model, side)
                if basis is None:
                    raise AtlasError(f"the model '{model.name}' has no hand-pose basis")
                what = [0.0] * basis[2].shape[0]
            elif self.pose == "REST":
                what = "rest"
            else:
                what = self.pose.lower()
            api.hand_pose(rig, side, what, self.amount, key=self.key or auto)
        return {"FINISHED"}


class ATLAS_OT_hand_key(AtlasOperatorMixin, bpy.types.Operator):
    """Insert rotation keyframes on the hand's bones at the current frame"""

    bl_idname = "atlas.hand_key"
    bl_label = "Key Hand"
    bl_options = {"REGISTER", "UNDO"}

    side: EnumProperty(name="Hand", items=SIDE_ITEMS, default="BOTH")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        rig = character.active_rig(context)
        n = sum(api.key_hand_pose(rig, s) for s in _sides(self.side))
        self.report({"INFO"}, f"Keyed {n} bones at frame {context.scene.frame_current}")
        return {"FINISHED"}


class ATLAS_OT_hand_mirror(AtlasOperatorMixin, bpy.types.Operator):
    """Copy one hand's pose onto the other hand (mirrored)"""

    bl_idname = "atlas.hand_mirror"
    bl_label = "Mirror Hand"
    bl_options = {"REGISTER", "UNDO"}

    source: EnumProperty(name="From", items=SIDE_ITEMS[:2], default="LEFT")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        rig = character.active_rig(context)
        api.mirror_hand(rig, self.source.lower(), key=context.scene.tool_settings.use_keyframe_insert_auto)
        return {"FINISHED"}


class ATLAS_OT_hand_sync_sliders(AtlasOperatorMixin, bpy.types.Operator):
    """Set the hand-basis sliders to the closest fit of the hands' current (e.g. hand-posed) pose"""

    bl_idname = "atlas.hand_sync_sliders"
    bl_label = "Sliders from Pose"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        api.sync_hand_sliders(character.active_rig(context))
        return {"FINISHED"}


def _lod_items(self, context):
    rig = character.active_rig(context)
    key = rig.atlas.model_path if rig is not None else None
    items = _LOD_MENU.get(key)
    if items is None:
        names = []
        if rig is not None:
            try:
                names = list(character.model_for(rig).lod_names)
            except Exception:  # noqa: BLE001 - enum callbacks must never raise
                names = []
        items = [("FULL", "Full", "The model's full mesh")]
        items += [(n, n.replace("_", " ").title(), f"Level of detail '{n}'") for n in names]
        _LOD_MENU[key] = items  # Blender needs a reference to dynamic enum items
    return items


_LOD_MENU = caches.cache(
    "lod_menu_items", caches.Lifetime.BLEND, "Detail menu items by the active character's model path"
)


class ATLAS_OT_set_lod(AtlasOperatorMixin, bpy.types.Operator):
    """Switch the active character's body mesh to a level of detail of its model"""

    bl_idname = "atlas.set_lod"
    bl_label = "Level of Detail"
    bl_options = {"REGISTER", "UNDO"}

    lod: EnumProperty(name="Level of Detail", items=_lod_items)
    name: StringProperty(name="Name", default="", options={"SKIP_SAVE", "HIDDEN"}, description="LOD name (overrides)")

    @classmethod
    def poll(cls, context):
        return _rig_poll(context)

    def run(self, context):
        rig = character.active_rig(context)
        target = self.name or self.lod
        api.set_lod(rig, None if target == "FULL" else target)
        body = character.body_of(rig)
        self.report({"INFO"}, f"'{rig.name}': {rig.atlas.lod or 'full'} mesh, {len(body.data.vertices)} vertices")
        return {"FINISHED"}


OPERATOR_CLASSES = (
    ATLAS_OT_solve_measurements,
    ATLAS_OT_measure_targets_from_current,
    ATLAS_OT_hand_pose,
    ATLAS_OT_hand_key,
    ATLAS_OT_hand_mirror,
    ATLAS_OT_hand_sync_sliders,
    ATLAS_OT_set_lod,
)
