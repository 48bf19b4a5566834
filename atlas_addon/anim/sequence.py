"""ATLAS parameter sequences on a character: file -> keyframes (:func:`load_params_sequence`) and
keyframes -> file (:func:`save_params_sequence`). Format and validation: ``core/sequence.py``.

Loading creates one new action on the armature object: per-frame fields become keys (linear, one
per frame) on the channels ``api.set_params`` writes — pose-bone ``rotation_euler`` (pose), the
object's ``rotation_euler`` / ``location`` (global transform) and ``atlas.<collection>[i].value``
(expression, and identity when asked for); constant fields become the channels' static values.
Saving samples the character at every frame of a range (whatever drives it: these keys, a retargeted
BVH, hand keys), so keys written by a load come back bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from .. import character
from ..bridge import anim_io
from ..core import ranges
from ..core.errors import AtlasError, OutputError
from ..core.sequence import FIELDS, IDENTITY_FIELDS, ParamsSequence
from .state import RigState

__all__ = ["SequenceLoadResult", "load_params_sequence", "sample_params", "save_params_sequence"]

_COLLECTION = {
    "shape": "shape",
    "expression": "expression",
    "skeleton": "skeleton",
    "skeletal_attributes": "attributes",
}
_RANGES = {
    "shape": ranges.SHAPE_RANGE,
    "expression": ranges.EXPRESSION_RANGE,
    "skeleton": ranges.LATENT_RANGE,
    "skeletal_attributes": ranges.ATTRIBUTE_RANGE,
}


@dataclass
class SequenceLoadResult:
    path: str
    action: str = ""
    frame_start: int = 0
    frame_end: int = 0
    fps: float = 0.0
    animated: list[str] = field(default_factory=list)
    constant: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0
    state: RigState | None = field(default=None, repr=False)

    def undo(self) -> None:
        if self.state is not None:
            self.state.restore()
            self.state = None
        act = bpy.data.actions.get(self.action) if self.action else None
        if act is not None and act.users == 0:
            bpy.data.actions.remove(act)


def load_params_sequence(
    rig,
    path,
    identity: bool = True,
    allow_other_model: bool = False,
    frame_start: int | None = None,
    set_scene_rate: bool = False,
    extend_scene: bool = True,
    context=None,
) -> SequenceLoadResult:
    """Key a parameter sequence onto a character (see the module docstring).

    identity : also apply the file's shape / skeleton / attribute fields (if it has them)
    allow_other_model : accept a sequence written for another model with the same sizes
    frame_start : scene frame of the first sequence frame (None = the file's ``frame_start``)
    set_scene_rate : set the scene's frame rate to the file's (else one file frame per scene frame)
    """
    t0 = time.perf_counter()
    rig = character.rig_of(rig)
    if rig is None:
        raise AtlasError("not an ATLAS character")
    ctx = context or bpy.context
    scene = ctx.scene
    model = character.model_for(rig)
    seq = ParamsSequence.load(path)
    seq.check_model(model, allow_other_model)
    res = SequenceLoadResult(str(path), fps=seq.fps)
    scene_fps = scene.render.fps / scene.render.fps_base
    if not set_scene_rate and abs(seq.fps / scene_fps - 1.0) > 1e-3:
        res.warnings.append(
            f"the sequence is {seq.fps:g} fps, the scene {scene_fps:g} fps: one sequence frame per scene frame"
        )
    for name in seq.fields:
        vec = seq.fields[name]
        lo_hi = _RANGES.get(name)
        if lo_hi is not None and (vec.min() < lo_hi[0] or vec.max() > lo_hi[1]):
            res.warnings.append(f"{name} values outside [{lo_hi[0]:g}, {lo_hi[1]:g}] are clamped by Blender")
    start = seq.frame_start if frame_start is None else int(frame_start)
    frames = start + np.arange(seq.num_frames, dtype=np.float64)
    state = RigState.capture(rig, scene)
    done = False
    try:
        base = character.get_params(rig, model)
        static = base.copy()
        use = [n for n in FIELDS if n in seq.fields and (identity or n not in IDENTITY_FIELDS)]
        res.skipped = [n for n in seq.fields if n not in use]
        for n in use:
            setattr(static, n, np.asarray(seq.value(n, 0), dtype=np.float64))
        character.set_params(rig, static, model)  # static values (= frame 0 of animated fields)
        action, slot, fcs = anim_io.new_action(rig, f"{rig.name}|{Path(path).stem}")
        res.action = action.name
        order = character.bone_order(rig, model)
        for n in use:
            if not seq.is_animated(n):
                res.constant.append(n)
                continue
            res.animated.append(n)
            a = seq.fields[n]
            if n == "pose":
                for k, pb in enumerate(rig.pose.bones):
                    j = int(order[k])
                    dp = f'pose.bones["{bpy.utils.escape_identifier(pb.name)}"].rotation_euler'
                    for axis in range(3):
                        anim_io.write_fcurve(fcs, dp, axis, frames, a[:, j, axis], group=pb.name)
            elif n in ("global_rotation", "global_translation"):
                dp = "rotation_euler" if n == "global_rotation" else "location"
                for axis in range(3):
                    anim_io.write_fcurve(fcs, dp, axis, frames, a[:, axis], group="Object Transforms")
            else:
                coll = _COLLECTION[n]
                lo, hi = _RANGES[n]
                for i in range(a.shape[1]):
                    anim_io.write_fcurve(
                        fcs, f"atlas.{coll}[{i}].value", 0, frames, np.clip(a[:, i], lo, hi), group=f"ATLAS {n}"
                    )
        action["atlas_sequence"] = str(path)
        anim_io.assign_action(rig, action, slot)
        if set_scene_rate:
            scene.render.fps = max(1, round(seq.fps))
            scene.render.fps_base = scene.render.fps / seq.fps
        res.frame_start = start
        res.frame_end = start + seq.num_frames - 1
        if extend_scene and scene.frame_end < res.frame_end:
            scene.frame_end = res.frame_end
        rig.update_tag()
        res.state = state
        done = True
    finally:
        if not done:
            state.restore()
            act = bpy.data.actions.get(res.action) if res.action else None
            if act is not None:
                bpy.data.actions.remove(act)
    res.seconds = time.perf_counter() - t0
    return res


def sample_params(rig, frame_start: int, frame_end: int, context=None, progress=None) -> list:
    """The character's parameters at every frame of a range (the current frame is restored)."""
    rig = character.rig_of(rig)
    if rig is None:
        raise AtlasError("not an ATLAS character")
    if frame_end < frame_start:
        raise AtlasError(f"empty frame range {frame_start}..{frame_end}")
    scene = (context or bpy.context).scene
    model = character.model_for(rig)
    keep = (scene.frame_current, scene.frame_subframe)
    # Parameters are channels of the armature object; the body (skinning, shape keys, baked
    # correctives) need not be evaluated to read them: hidden while sampling, ~10x faster per frame.
    body = character.body_of(rig)
    hide = body is not None and not body.hide_viewport
    out = []
    try:
        if hide:
            body.hide_viewport = True
        for i, f in enumerate(range(int(frame_start), int(frame_end) + 1)):
            scene.frame_set(f)
            out.append(character.get_params(rig, model))
            if progress is not None:
                progress(i)
    finally:
        if hide:
            body.hide_viewport = False
        scene.frame_set(keep[0], subframe=keep[1])
    return out


def save_params_sequence(
    rig, path, frame_start: int, frame_end: int, identity: bool = True, context=None, extra: dict | None = None
) -> ParamsSequence:
    """Write the character's parameters over a frame range to ``path`` (``.npz`` or ``.json``)."""
    rig = character.rig_of(rig)
    if rig is None:
        raise AtlasError("not an ATLAS character")
    path = Path(path)
    if path.suffix.lower() not in (".npz", ".json"):
        raise OutputError(f"{path}: a parameter sequence is written as .npz or .json")
    if not path.parent.is_dir():
        raise OutputError(f"{path.parent}: no such folder")
    scene = (context or bpy.context).scene
    model = character.model_for(rig)
    frames = sample_params(rig, frame_start, frame_end, context)
    include = tuple(n for n in FIELDS if identity or n not in IDENTITY_FIELDS)
    fps = scene.render.fps / scene.render.fps_base
    info = {"source": "Blender", "character": rig.name, **(extra or {})}
    seq = ParamsSequence.from_frames(frames, model, fps, int(frame_start), include=include, extra=info)
    try:
        seq.save(path)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc}") from None
    return seq
