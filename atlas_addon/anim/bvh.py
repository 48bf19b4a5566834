"""BVH onto an ATLAS character: Blender's bundled importer reads the file into a temporary armature
(in a temporary scene, always removed), the retargeting maths of ``core/retarget.py`` turn its
evaluated world-space rotation deltas into ATLAS poses, and the result becomes one new action on the
character: Euler keys on the mapped pose bones, location keys on the armature object (root motion).

The file is validated by :func:`atlas_addon.core.bvh.read_bvh` before Blender sees it, the joint
names are mapped before anything is created, and a failed or cancelled import restores the
character (:class:`~atlas_addon.anim.state.RigState`). Correctives are baked by the caller
(``api.import_bvh``, the operator) with the existing bake, so this module stays on its layer.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from .. import character
from ..bridge import anim_io, armature_io
from ..core import bvh as core_bvh
from ..core import retarget as rt
from ..core.errors import AtlasError, MotionError
from ..log import get_logger
from .state import RigState

log = get_logger(__name__)

__all__ = ["RATES", "BvhImportOptions", "BvhImportResult", "BvhImporter", "import_bvh"]

RATES = ("RESAMPLE", "FRAMES", "SET_SCENE")
TEMP_SCENE = "ATLAS_bvh_import"
PLACEMENT_KEY = "atlas_placement"  # action custom property: the character's transform the motion is relative to


@dataclass
class BvhImportOptions:
    """mapping : built-in map name ("atlas", "cmu", "mixamo"), JSON file path, dict, JointMap, or None (auto)
    frame_start : scene frame of the first imported frame
    scale_root : scale root motion by the leg-length ratio (else only convert units)
    source_frames : (first, last) 1-based BVH frames to import (None = all)
    rate : "RESAMPLE" (keep the motion's speed at the scene's frame rate), "FRAMES" (one BVH frame per
        scene frame), "SET_SCENE" (set the scene's frame rate to the file's, one frame each)
    axes : "AUTO", "Y" (Y up, facing +Z) or "Z" (Z up, facing −Y)
    unit : metres per BVH unit (None = automatic) for ``scale_root=False``
    extend_scene : extend the scene's end frame to the motion's last frame (never shortens it)
    """

    mapping: object = None
    frame_start: int = 1
    scale_root: bool = True
    source_frames: tuple[int, int] | None = None
    rate: str = "RESAMPLE"
    axes: str = "AUTO"
    unit: float | None = None
    extend_scene: bool = True
    action_name: str | None = None


@dataclass
class BvhImportResult:
    path: str
    action: str = ""
    frame_start: int = 0
    frame_end: int = 0
    source_frames: tuple[int, int] = (0, 0)
    source_fps: float = 0.0
    scene_fps: float = 0.0
    resampled: bool = False
    map_name: str = ""
    mapped: dict[str, str] = field(default_factory=dict)
    unmapped_atlas_joints: list[str] = field(default_factory=list)
    unused_source_joints: list[str] = field(default_factory=list)
    plan: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    baked_keys: int = 0
    state: RigState | None = field(default=None, repr=False)

    @property
    def num_frames(self) -> int:
        return self.frame_end - self.frame_start + 1

    def undo(self) -> None:
        """Put the character back as it was before the import and delete the new action."""
        if self.state is not None:
            self.state.restore()
            self.state = None
        act = bpy.data.actions.get(self.action) if self.action else None
        if act is not None and act.users == 0:
            bpy.data.actions.remove(act)

    def summary(self) -> str:
        s = (
            f"{self.num_frames} frames ({self.frame_start}..{self.frame_end}) from '{Path(self.path).name}' "
            f"with the '{self.map_name}' map: {len(self.mapped)} joints mapped"
        )
        if self.unmapped_atlas_joints:
            s += f", {len(self.unmapped_atlas_joints)} ATLAS joints left at rest"
        if self.unused_source_joints:
            s += f", {len(self.unused_source_joints)} BVH joints unused"
        return s


def _bone_lookup(arm, names: list[str]) -> list[int]:
    """pose.bones index of each parsed BVH joint (Blender truncates names to 63 bytes)."""
    index = {pb.name: i for i, pb in enumerate(arm.pose.bones)}
    out = []
    for n in names:
        k = index.get(n)
        if k is None:
            k = index.get(n.encode("utf-8")[:63].decode("utf-8", errors="ignore"))
        if k is None:
            raise MotionError(f"Blender's BVH importer did not create joint {n!r}")
        out.append(k)
    return out


class _TempArmature:
    """Blender's importer into the current scene (it needs an active object and edit mode), then the
    armature moves to a private scene so sampling it never evaluates the user's scene. Selection,
    active object and mode are restored; everything the importer created is removed on close."""

    def __init__(self, context, path: str):
        self.scene = None
        self.objects: list = []
        self.data_before = {k: set(getattr(bpy.data, k)) for k in ("objects", "armatures", "actions")}
        vl = context.view_layer
        active = vl.objects.active
        mode = active.mode if active is not None else "OBJECT"
        selected = [o for o in vl.objects if o.select_get()]
        try:
            if mode != "OBJECT":
                bpy.ops.object.mode_set(mode="OBJECT")
            with context.temp_override(collection=context.scene.collection):
                # axes handled by the retargeting (identity here); one BVH frame per Blender frame
                bpy.ops.import_anim.bvh(
                    filepath=path,
                    axis_forward="Y",
                    axis_up="Z",
                    frame_start=1,
                    use_fps_scale=False,
                    update_scene_fps=False,
                    update_scene_duration=False,
                    rotate_mode="NATIVE",
                    global_scale=1.0,
                )
        except Exception as exc:  # noqa: BLE001 - the bundled importer raises anything on odd files
            self.close()
            raise MotionError(f"Blender's BVH importer failed on {Path(path).name}: {exc}") from None
        finally:
            for o in vl.objects:
                o.select_set(o in selected)
            vl.objects.active = active
            if active is not None and mode != "OBJECT" and active.name in vl.objects:
                try:
                    bpy.ops.object.mode_set(mode=mode)
                except RuntimeError:
                    log.warning("could not restore mode %s of '%s'", mode, active.name)
        self.objects = [o for o in bpy.data.objects if o not in self.data_before["objects"]]
        arms = [o for o in self.objects if o.type == "ARMATURE"]
        if len(arms) != 1:
            self.close()
            raise MotionError(f"Blender's BVH importer created {len(arms)} armatures from {Path(path).name}")
        self.armature = arms[0]
        self.scene = bpy.data.scenes.new(TEMP_SCENE)
        for o in self.objects:
            for c in list(o.users_collection):
                c.objects.unlink(o)
            self.scene.collection.objects.link(o)

    def sample(self, frames: np.ndarray, progress=None) -> tuple[np.ndarray, np.ndarray]:
        """Per Blender frame: (rotation deltas (F, n, 3, 3), head positions (F, n, 3)), pose.bones order."""
        arm = self.armature
        rest = armature_io.read_rest_matrices(arm)[:, :3, :3]
        n = rest.shape[0]
        rot = np.empty((len(frames), n, 3, 3))
        pos = np.empty((len(frames), n, 3))
        vl = self.scene.view_layers[0]
        for i, f in enumerate(frames):
            self.scene.frame_set(int(f))
            ev = arm.evaluated_get(vl.depsgraph)
            m = armature_io.read_armature_pose(ev)
            r = m[:, :3, :3]
            r = r / np.linalg.norm(r, axis=1, keepdims=True)  # BVH bones carry no scale; be safe
            rot[i] = r @ np.swapaxes(rest, -1, -2)
            pos[i] = m[:, :3, 3]
            if progress is not None:
                progress(i)
        return rot, pos

    def close(self) -> None:
        for o in [o for o in bpy.data.objects if o not in self.data_before["objects"]]:
            bpy.data.objects.remove(o, do_unlink=True)
        for kind in ("armatures", "actions"):
            coll = getattr(bpy.data, kind)
            for d in [d for d in coll if d not in self.data_before[kind]]:
                coll.remove(d)
        if self.scene is not None:
            bpy.data.scenes.remove(self.scene)
            self.scene = None


def _placement(rig) -> np.ndarray:
    """The transform the motion is relative to: the one stored by a previous import's action (so
    importing again does not stack), else the character's current object transform."""
    ad = rig.animation_data
    act = ad.action if ad is not None else None
    if act is not None and PLACEMENT_KEY in act:
        vals = np.array(act[PLACEMENT_KEY], dtype=np.float64)
        if vals.size == 16 and np.isfinite(vals).all():
            return vals.reshape(4, 4)
    return np.array(rig.matrix_basis, dtype=np.float64)


class BvhImporter:
    """One import, run step by step (:meth:`steps`, for the modal operator) or at once (:meth:`run`).

    Closing :meth:`steps` early (Esc) removes the temporary data and restores the character.
    """

    def __init__(self, rig, path, options: BvhImportOptions | None = None, context=None):
        self.rig = character.rig_of(rig)
        if self.rig is None:
            raise AtlasError(f"'{getattr(rig, 'name', rig)}' is not an ATLAS character")
        self.path = str(Path(path).expanduser())
        self.options = options or BvhImportOptions()
        if self.options.rate not in RATES:
            raise ValueError(f"rate must be one of {', '.join(RATES)}, not {self.options.rate!r}")
        self.context = context or bpy.context
        self.result = BvhImportResult(self.path)

    def run(self, verbose: bool = False) -> BvhImportResult:
        last = -1
        for frac, msg in self.steps():
            pct = int(100 * frac)
            if verbose and pct // 20 != last:
                last = pct // 20
                print(f"[atlas] BVH import: {pct}% {msg}", flush=True)
        return self.result

    def steps(self) -> Iterator[tuple[float, str]]:
        opts = self.options
        res = self.result
        rig = self.rig
        scene = self.context.scene
        t0 = time.perf_counter()
        model = character.model_for(rig)
        params = character.get_params(rig, model)
        jmap = rt.get_map(opts.mapping)  # a bad map fails before a large file is read
        bvh = core_bvh.read_bvh(self.path)
        res.warnings += bvh.warnings
        resolution = rt.resolve_auto(bvh.names, list(model.joint_names), jmap)
        if resolution.missing_targets:
            res.warnings.append(
                f"map '{resolution.map_name}' names joints the model does not have: "
                + ", ".join(resolution.missing_targets)
            )
        first, last = (1, bvh.num_frames) if opts.source_frames is None else map(int, opts.source_frames)
        if not 1 <= first <= last <= bvh.num_frames:
            raise MotionError(f"frame range {first}..{last} is outside the file's 1..{bvh.num_frames}")
        res.timings["read"] = time.perf_counter() - t0
        yield 0.05, "read"
        t = time.perf_counter()
        tmp = _TempArmature(self.context, self.path)
        state = None
        done = False
        try:
            lookup = _bone_lookup(tmp.armature, bvh.names)
            res.timings["blender_import"] = time.perf_counter() - t
            yield 0.1, "imported"
            t = time.perf_counter()
            frames = np.arange(first, last + 1)  # Blender frame k holds BVH frame k (importer frame_start=1)
            n = len(frames)
            prog: list[int] = [0]

            def tick(i: int) -> None:
                prog[0] = i

            rot = np.empty((n, len(bvh.names), 3, 3))
            pos = np.empty((n, len(bvh.names), 3))
            chunk = max(1, n // 20)
            for c0 in range(0, n, chunk):
                r, p = tmp.sample(frames[c0 : c0 + chunk], tick)
                rot[c0 : c0 + chunk] = r[:, lookup]
                pos[c0 : c0 + chunk] = p[:, lookup]
                yield 0.1 + 0.6 * min(1.0, (c0 + chunk) / n), f"sampled {min(n, c0 + chunk)}/{n} frames"
            res.timings["sample"] = time.perf_counter() - t
        finally:
            tmp.close()
        t = time.perf_counter()
        source = rt.SourceSkeleton.from_bvh(bvh)
        plan = rt.plan_retarget(
            model, params, source, resolution, opts.scale_root, opts.unit, opts.axes, first_frame_positions=pos[0]
        )
        scene_fps = scene.render.fps / scene.render.fps_base
        if opts.rate == "SET_SCENE":
            target_fps = bvh.fps
        else:
            target_fps = scene_fps
        times = rt.sample_times(n, bvh.fps, target_fps, 0, n - 1, resample_rate=opts.rate == "RESAMPLE")
        rot2, pos2 = rt.resample(rot, pos, times)
        out = rt.retarget(plan, rot2, pos2)
        res.timings["retarget"] = time.perf_counter() - t
        yield 0.8, "retargeted"
        t = time.perf_counter()
        state = RigState.capture(rig, scene)
        try:
            self._write(model, plan, out, bvh, scene, target_fps)
            res.source_frames = (first, last)
            res.source_fps = bvh.fps
            res.scene_fps = target_fps
            res.resampled = bool(opts.rate == "RESAMPLE" and not np.allclose(times, np.round(times)))
            res.map_name = resolution.map_name
            res.mapped = resolution.mapping()
            res.unmapped_atlas_joints = resolution.unmapped_target
            res.unused_source_joints = resolution.unmapped_source
            res.plan = plan.summary()
            res.warnings += plan.notes
            res.state = state
            res.timings["keyframes"] = time.perf_counter() - t
            res.timings["total"] = time.perf_counter() - t0
            done = True
        finally:
            if not done:
                state.restore()
                act = bpy.data.actions.get(res.action) if res.action else None
                if act is not None and act is not state.action:
                    bpy.data.actions.remove(act)
        yield 1.0, "done"

    def _write(self, model, plan: rt.RetargetPlan, out: rt.RetargetResult, bvh, scene, target_fps: float) -> None:
        opts = self.options
        rig = self.rig
        res = self.result
        F = out.pose.shape[0]
        frames = opts.frame_start + np.arange(F, dtype=np.float64)
        placement = _placement(rig)
        name = opts.action_name or f"{rig.name}|{Path(self.path).stem}"
        action, slot, fcs = anim_io.new_action(rig, name)
        res.action = action.name
        order = character.bone_order(rig, model)
        mapped = plan.source_of >= 0
        for pb in rig.pose.bones:
            if pb.rotation_mode != "XYZ":
                pb.rotation_mode = "XYZ"
        for k, pb in enumerate(rig.pose.bones):
            j = int(order[k])
            if not mapped[j]:
                continue
            path = f'pose.bones["{bpy.utils.escape_identifier(pb.name)}"].rotation_euler'
            for axis in range(3):
                anim_io.write_fcurve(fcs, path, axis, frames, out.pose[:, j, axis], group=pb.name)
        first_pose = np.where(mapped[:, None], out.pose[0], 0.0)
        armature_io.write_pose_rotations(rig, first_pose, order)
        loc = out.root_offset @ placement[:3, :3].T + placement[:3, 3]
        for axis in range(3):
            anim_io.write_fcurve(fcs, "location", axis, frames, loc[:, axis], group="Object Transforms")
        rig.location = [float(x) for x in loc[0]]
        action[PLACEMENT_KEY] = [float(x) for x in placement.reshape(-1)]  # row-major 4x4
        action["atlas_source"] = str(self.path)
        action["atlas_map"] = plan.resolution.map_name
        anim_io.assign_action(rig, action, slot)
        if opts.rate == "SET_SCENE":
            fps = bvh.fps
            scene.render.fps = max(1, round(fps))
            scene.render.fps_base = scene.render.fps / fps
        res.frame_start = int(opts.frame_start)
        res.frame_end = int(opts.frame_start + F - 1)
        if opts.extend_scene and scene.frame_end < res.frame_end:
            scene.frame_end = res.frame_end
        rig.update_tag()


def import_bvh(rig, path, options: BvhImportOptions | None = None, context=None, verbose=False) -> BvhImportResult:
    """Import a BVH file onto a character (no corrective bake; see ``api.import_bvh``)."""
    return BvhImporter(rig, path, options, context).run(verbose)
