"""Hand poses on a character: presets and basis sliders write the finger bones (core.hands).

The finger bones carry the pose, so it is keyable like any pose (:func:`key`, or Blender's
auto-keying), plays back, exports, and the live pose correctives follow it. The basis sliders
(``Object.atlas.hand_left`` / ``hand_right``, one item per basis component) set the hand to
``mean + Σ c · component`` of the model's ``hand_pca_<side>`` block; applying a preset sets the
sliders to the preset's projection (without writing the bones again), so slider tweaks start from
it. Only the hand's own bones are written; the rest of the pose is untouched.
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import character
from ..bridge import armature_io
from ..core import hands as core_hands
from ..core.errors import AtlasError

__all__ = ["GUARD", "apply", "apply_sliders", "fill_sliders", "key", "mirror", "sliders_of", "sync_sliders"]

#: non-empty while sliders are written programmatically: their update callbacks then do nothing
GUARD: list = []


def _side(side: str) -> str:
    s = core_hands.SIDES.get(side)
    if s is None:
        raise AtlasError(f"hand side must be 'left' or 'right', got {side!r}")
    return "left" if s == "L" else "right"


def sliders_of(rig, side: str):
    return rig.atlas.hand_left if _side(side) == "left" else rig.atlas.hand_right


def fill_sliders(rig, model) -> None:
    """Create one slider per basis component (none when the model has no hand basis)."""
    for side in ("left", "right"):
        coll = sliders_of(rig, side)
        basis = core_hands.hand_basis(model, side)
        n = 0 if basis is None else basis[2].shape[0]
        if len(coll) == n:
            continue
        coll.clear()
        for k in range(n):
            coll.add().name = f"{side}_{k:02d}"


def _hand_joints(model, side: str) -> np.ndarray:
    lay = core_hands.hand_layout(model, side)
    if lay is None:
        raise AtlasError(f"the model '{model.name}' has no recognisable {side} hand")
    return np.array(lay.joints, dtype=np.int64)


def _write_hand(rig, model, pose: np.ndarray, joints: np.ndarray) -> None:
    """Write the hand joints' rotations (XYZ mode) and tag the rig; other bones keep their channels."""
    names = [model.joint_names[int(j)] for j in joints]
    for n in names:  # a user may have switched a finger to quaternions: the preset needs Euler
        pb = rig.pose.bones[n]
        if pb.rotation_mode != "XYZ":
            pb.rotation_mode = "XYZ"
    order = character.bone_order(rig, model)
    full = armature_io.read_pose_rotations(rig, order)
    full[joints] = pose[joints]
    armature_io.write_pose_rotations(rig, full, order)
    rig.update_tag()


def key(rig, side: str, frame: float | None = None) -> int:
    """Insert rotation keyframes on the hand's bones (at ``frame``, default the current frame)."""
    model = character.model_for(rig)
    f = bpy.context.scene.frame_current if frame is None else frame
    n = 0
    for j in _hand_joints(model, _side(side)):
        pb = rig.pose.bones[model.joint_names[int(j)]]
        pb.keyframe_insert("rotation_euler", frame=f, group=pb.name)
        n += 1
    return n


def _auto_key(rig, side: str, context) -> None:
    scene = getattr(context, "scene", None) if context is not None else None
    ts = getattr(scene, "tool_settings", None)
    if ts is not None and ts.use_keyframe_insert_auto:
        key(rig, side, scene.frame_current)


def apply(rig, side: str, name_or_coefficients, amount: float = 1.0, keyframe: bool = False, frame=None) -> np.ndarray:
    """Pose one hand: a preset name (``core.hands.PRESETS``) or basis coefficients, blended from
    the current pose by ``amount``. Returns the pose (J, 3) written. Raises AtlasError."""
    side = _side(side)
    model = character.model_for(rig)
    p = character.get_params(rig, model)
    try:
        q = core_hands.apply_hand_pose(model, p, side, name_or_coefficients, amount)
    except ValueError as exc:
        raise AtlasError(str(exc)) from None
    joints = _hand_joints(model, side)
    _write_hand(rig, model, q.pose, joints)
    sync_sliders(rig, side, model, q.pose)
    if keyframe:
        key(rig, side, frame)
    return q.pose


def sync_sliders(rig, side: str, model=None, pose: np.ndarray | None = None) -> None:
    """Set a hand's sliders to the basis projection of its pose (the current one by default)
    without writing the bones (no update callbacks run)."""
    model = model or character.model_for(rig)
    coll = sliders_of(rig, side)
    if core_hands.hand_basis(model, side) is None or not len(coll):
        return
    if pose is None:
        pose = character.get_params(rig, model).pose
    c = core_hands.project_to_basis(model, side, pose)[: len(coll)]
    GUARD.append(True)
    try:
        armature_io.write_values(coll, np.clip(c, -5.0, 5.0))
    finally:
        GUARD.pop()


def apply_sliders(rig, side: str, context=None) -> None:
    """The slider update: set the hand to the basis pose of the sliders' coefficients."""
    side = _side(side)
    model = character.model_for(rig)
    coll = sliders_of(rig, side)
    c = armature_io.read_values(coll)
    p = character.get_params(rig, model)
    q = core_hands.apply_hand_pose(model, p, side, c, 1.0)
    joints = core_hands.hand_basis(model, side)[0]
    _write_hand(rig, model, q.pose, joints)
    _auto_key(rig, side, context)


def mirror(rig, source: str = "left", keyframe: bool = False) -> np.ndarray:
    """Copy the ``source`` hand's pose onto the other hand, mirrored ((a, b, c) -> (a, -b, -c) on
    the mirror joint). Needs the model's mirror block. Returns the pose written."""
    source = _side(source)
    other = "right" if source == "left" else "left"
    model = character.model_for(rig)
    mir = model.mirror()
    if mir is None:
        raise AtlasError(f"the model '{model.name}' has no mirror block")
    jm = mir[1]
    p = character.get_params(rig, model)
    src = _hand_joints(model, source)
    pose = p.pose.copy()
    pose[jm[src]] = p.pose[src] * core_hands.MIRROR
    dst = _hand_joints(model, other)
    _write_hand(rig, model, pose, dst)
    sync_sliders(rig, other, model, pose)
    if keyframe:
        key(rig, other)
    return pose
