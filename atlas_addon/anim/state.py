"""Snapshot and restore of what an animation import changes on a character, so that a failed or
cancelled import leaves the scene as it was (assigned action and slot, pose-bone rotations and
modes, object transform, parameter values, the scene's frame range and rate)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import character
from ..bridge import armature_io

__all__ = ["MAX_FRAME", "RigState", "check_frame_range"]

MAX_FRAME = 1_048_574  # Blender's MAXFRAME: keys beyond it can never be played or rendered

_COLLECTIONS = ("shape", "expression", "skeleton", "attributes")


def check_frame_range(first: int, count: int, error) -> None:
    """Raise ``error(message)`` when frames ``first .. first + count - 1`` leave Blender's ±MAX_FRAME."""
    last = first + count - 1
    if not (first >= -MAX_FRAME and last <= MAX_FRAME):
        raise error(
            f"frames {first:,}..{last:,} ({count:,} frames) are outside Blender's frames -{MAX_FRAME:,}..{MAX_FRAME:,}"
        )


@dataclass
class RigState:
    rig: object
    scene: object
    action: object = None
    slot: object = None
    modes: list[str] = field(default_factory=list)
    euler: np.ndarray | None = None
    quat: np.ndarray | None = None
    axis_angle: np.ndarray | None = None
    obj: tuple = ()
    values: dict[str, np.ndarray] = field(default_factory=dict)
    scene_values: tuple = ()

    @classmethod
    def capture(cls, rig, scene) -> RigState:
        ad = rig.animation_data
        st = cls(rig, scene)
        if ad is not None:
            st.action = ad.action
            st.slot = getattr(ad, "action_slot", None)
        st.modes = [pb.rotation_mode for pb in rig.pose.bones]
        st.euler, st.quat, st.axis_angle = armature_io.read_rotation_channels(rig)
        st.obj = (
            tuple(rig.location),
            rig.rotation_mode,
            tuple(rig.rotation_euler),
            tuple(rig.rotation_quaternion),
            tuple(rig.rotation_axis_angle),
        )
        st.values = {k: armature_io.read_values(getattr(rig.atlas, k)) for k in _COLLECTIONS}
        r = scene.render
        st.scene_values = (scene.frame_start, scene.frame_end, r.fps, r.fps_base)
        return st

    def restore(self) -> None:
        rig = self.rig
        ad = rig.animation_data
        if ad is not None or self.action is not None:
            ad = rig.animation_data_create()
            ad.action = self.action
            if self.slot is not None and hasattr(ad, "action_slot"):
                ad.action_slot = self.slot
        pbs = rig.pose.bones
        for pb, mode in zip(pbs, self.modes):
            pb.rotation_mode = mode
        pbs.foreach_set("rotation_euler", self.euler.astype(np.float32).reshape(-1))
        pbs.foreach_set("rotation_quaternion", self.quat.astype(np.float32).reshape(-1))
        pbs.foreach_set("rotation_axis_angle", self.axis_angle.astype(np.float32).reshape(-1))
        loc, mode, eul, quat, aa = self.obj
        rig.location = loc
        rig.rotation_mode = mode
        rig.rotation_euler = eul
        rig.rotation_quaternion = quat
        rig.rotation_axis_angle = aa
        for k, v in self.values.items():
            armature_io.write_values(getattr(rig.atlas, k), v)
        s = self.scene
        s.frame_start, s.frame_end, s.render.fps, s.render.fps_base = self.scene_values
        rig.update_tag()
        character.apply_identity(rig)  # the restored identity reaches the Key's mirror and the bones now
