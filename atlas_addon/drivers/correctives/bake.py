"""Bake live pose correctives of a frame range into keyframed shape keys on the character.

Each distinct corrective becomes one shape key ``ATLAS_corrective_bake_<frame>`` (absolute
coordinates = Basis + offsets) whose value is keyframed 1 on the frames it belongs to and 0 on the
neighbouring frames (linear interpolation, so sub-frames blend the two adjacent correctives).
Frames whose corrective equals the previous frame's reuse its key; rest frames need no key (the
layout is :mod:`atlas_addon.core.bakeplan`, shared with the exporter). A bake is for playback and
renders without the live handlers (another machine, a render farm). Files for engines come from
the export module (``api.export_character``, docs/export.md), which writes its own per-frame
corrective targets in the exported rest's space: Blender's exporters alone drop or zero these keys
(the corrective Geometry Nodes modifier makes the FBX exporter write no blend shapes at all).
While baked, the live evaluator leaves the character alone (its live key is zeroed); clearing the
bake switches live evaluation back.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import dataclass

import bpy
import numpy as np

from ... import character
from ...bridge import anim_io
from ...bridge import corrective_io as cio
from ...core import naming
from ...core.bakeplan import KeyAssigner
from ...core.errors import AtlasError
from ...log import echo, get_logger
from . import evaluator

log = get_logger(__name__)

BAKE_PREFIX = "ATLAS_corrective_bake_"


@dataclass
class BakeResult:
    frames: int = 0
    keys: int = 0
    max_offset: float = 0.0


def _body_key(rig):

    body = character.body_of(rig)
    if body is None or body.data.shape_keys is None:
        raise AtlasError(f"'{rig.name}' has no body mesh with shape keys")
    if naming.CORRECTIVE_KEY not in body.data.shape_keys.key_blocks:
        raise AtlasError(f"'{rig.name}' has no corrective shape key")
    if not rig.atlas.has_correctives:
        raise AtlasError(f"the model of '{rig.name}' has no pose correctives")
    return body, body.data.shape_keys


def baked_keys(rig) -> list:

    body = character.body_of(rig)
    if body is None or body.data.shape_keys is None:
        return []
    return [kb for kb in body.data.shape_keys.key_blocks if kb.name.startswith(BAKE_PREFIX)]


def clear_baked(rig) -> int:
    """Remove baked corrective keys (and their keyframes); live evaluation resumes."""

    body = character.body_of(rig)
    removed = 0
    if body is not None and body.data.shape_keys is not None:
        key = body.data.shape_keys
        fcs = anim_io.fcurves(key.animation_data)
        if fcs is not None:
            for fc in [fc for fc in fcs if fc.data_path.startswith(f'key_blocks["{BAKE_PREFIX}')]:
                fcs.remove(fc)
        for kb in baked_keys(rig):
            body.shape_key_remove(kb)
            removed += 1
        key.update_tag()
    rig.atlas.correctives_baked = False
    evaluator.mark_dirty()
    return removed


def _scene_and_view_layer(rig):
    """The scene (and a view layer showing the rig) whose frames are baked: the context's scene if
    the character is in it, else the first scene that holds the character — never a scene that does
    not show it (its frame changes would not move the rig)."""
    scenes = [s for s in (bpy.context.scene,) if s is not None and rig.name in s.objects]
    scenes += [s for s in rig.users_scene if s not in scenes]
    for scene in scenes:
        if scene == bpy.context.scene and rig.name in bpy.context.view_layer.objects:
            return scene, bpy.context.view_layer
        for vl in scene.view_layers:
            if rig.name in vl.objects:
                return scene, vl
    raise AtlasError(f"'{rig.name}' is in no scene's view layer: nothing to bake")


def iter_bake(rig, frame_start: int, frame_end: int, step: int = 1) -> Iterator[tuple[float, BakeResult]]:
    """Bake step by step on the character's own scene; yields (fraction done, result so far).
    Restores the scene's current frame.

    Closing the generator early (Esc in the modal operator) removes the partial bake.
    """
    if frame_end < frame_start:
        raise AtlasError(f"empty frame range {frame_start}..{frame_end}")
    scene, view_layer = _scene_and_view_layer(rig)
    body, key = _body_key(rig)
    clear_baked(rig)
    was_on = rig.atlas.correctives
    rig.atlas.correctives = True
    frames = list(range(int(frame_start), int(frame_end) + 1, max(1, int(step))))
    keep_frame = (scene.frame_current, scene.frame_subframe)
    result = BakeResult()
    basis = cio.read_key_coordinates(key.key_blocks[naming.BASIS_KEY])
    assigner = KeyAssigner()
    blocks: list = []  # key block of each schedule key
    finished = False
    try:
        for i, f in enumerate(frames):
            scene.frame_set(f)
            delta = evaluator.evaluate_now(rig, view_layer.depsgraph)
            if delta is None:
                raise AtlasError(f"'{rig.name}' has no live correctives to bake")
            _key, new = assigner.add(f, delta)
            if new:
                kb = body.shape_key_add(name=f"{BAKE_PREFIX}{f:05d}", from_mix=False)
                kb.slider_min, kb.slider_max = 0.0, 1.0
                kb.value = 0.0
                cio.write_key_coordinates(key, kb, basis + delta.reshape(-1).astype(np.float32))
                blocks.append(kb)
                result.keys += 1
                result.max_offset = max(result.max_offset, float(np.linalg.norm(delta, axis=1).max()))
            result.frames += 1
            yield (i + 1) / len(frames), result
        _keyframe(key, assigner.schedule, blocks)
        rig.atlas.correctives_baked = True
        finished = True
    finally:
        rig.atlas.correctives = was_on
        scene.frame_set(keep_frame[0], subframe=keep_frame[1])
        if not finished:
            clear_baked(rig)
        evaluator.mark_dirty()
        key.update_tag()


def _keyframe(key, schedule, blocks) -> None:
    """Value 1 on a key's own frames, 0 on the frames around them (linear in between)."""
    for k, kb in enumerate(blocks):
        for f, v in schedule.keyframes(k):
            kb.value = v
            kb.keyframe_insert("value", frame=f)
        kb.value = 0.0
    for fc in anim_io.fcurves(key.animation_data) or ():
        if fc.data_path.startswith(f'key_blocks["{BAKE_PREFIX}'):
            for kp in fc.keyframe_points:
                kp.interpolation = "LINEAR"


def bake(
    rig,
    frame_start: int,
    frame_end: int,
    step: int = 1,
    verbose: bool = False,
    progress: Callable[[float, BakeResult], None] | None = None,
) -> BakeResult:
    """Run :func:`iter_bake` to the end (scripts, headless). ``progress(fraction, result)`` is called
    after every frame (e.g. ``WindowManager.progress_update``); progress is logged every 10 % (INFO,
    shown on the console with ``verbose`` when the application configured no logging)."""
    result = BakeResult()
    last = -1
    with echo() if verbose else nullcontext():
        for frac, result in iter_bake(rig, frame_start, frame_end, step):
            if progress is not None:
                progress(frac, result)
            pct = int(frac * 100)
            if pct // 10 != last:
                last = pct // 10
                log.info(
                    "baking correctives of '%s': %d%% (%d frames, %d keys)", rig.name, pct, result.frames, result.keys
                )
    return result
