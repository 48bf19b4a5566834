"""Export a character for an animation pipeline: sample → plan (core) → export copy → write → clean up.

:func:`iter_export` is the one implementation (the operator drives it step by step with a progress
bar and Esc; :func:`export_character`, the API, the headless job and the main job run it to the
end). The user's character is only *read*: parameters and the evaluated pose at each exported
frame. The scene frame is restored after sampling an animation; the export copy lives in a
private scene and is deleted afterwards, also when anything fails or the user cancels. Copy
datablocks take the character's names (so files say ``ATLAS``, not ``ATLAS.001``): the user's
objects and their data are renamed for the duration of the write and renamed back.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import bpy
import numpy as np

from .. import character
from ..bridge import armature_io
from ..core import Params
from ..core import export_plan as ep
from ..core.errors import AtlasError, AtlasModelError
from ..core.posing import local_rotations
from ..core.rotation import matrix_to_euler_xyz
from ..log import get_logger
from . import copy as export_copy
from . import writers

log = get_logger(__name__)

__all__ = ["ExportResult", "export_character", "iter_export", "resolve_path"]

#: m: evaluated joints farther than this from the model's FK get a warning (bone locations are not exported)
JOINT_TOLERANCE = 1e-4


@dataclass
class ExportResult:
    path: str
    format: str
    preset: str
    frames: list[int]
    bytes: int
    seconds: float
    correctives: bool
    targets: dict[str, int]
    max_plan_error: float
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    files: list[str] = field(default_factory=list)
    plan: ep.ExportPlan | None = None

    def summary(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "format": self.format,
            "preset": self.preset,
            "frames": [self.frames[0], self.frames[-1]] if self.frames else [],
            "num_frames": len(self.frames),
            "bytes": self.bytes,
            "seconds": round(self.seconds, 4),
            "correctives": self.correctives,
            "targets": self.targets,
            "max_plan_error_m": self.max_plan_error,
            "warnings": self.warnings,
        }


# ---------------------------------------------------------------------------------------- checks
def resolve_path(path: str | os.PathLike, settings: ep.ExportSettings, character_name: str) -> Path:
    """The file to write: ``path`` itself, or a preset-named file inside ``path`` when it is a
    directory (an existing one, or a path ending with a separator). A file name without extension
    gets the preset's; a wrong extension for the format is an error."""
    raw = str(path)
    if not raw:
        raise ep.ExportError("no output path given")
    p = Path(bpy.path.abspath(raw) if raw.startswith("//") else raw).expanduser()
    if p.is_dir() or raw.endswith((os.sep, "/")):
        return p / ep.export_file_name(character_name, settings)
    ext = p.suffix.lower()
    allowed = ep.FORMAT_EXTENSIONS[settings.format]
    if not ext:
        return p.with_suffix(settings.preset_data.extension[settings.format])
    if ext not in allowed:
        raise ep.ExportError(f"'{p.name}': a {settings.format} file must end with {' or '.join(allowed)}")
    return p


def check_writable(target: Path) -> None:
    """Fail early (before any work) when the file cannot be written."""
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ep.ExportError(f"cannot create the folder {parent}: {exc.strerror or exc}") from None
    if target.is_dir():
        raise ep.ExportError(f"{target} is a folder")
    if target.exists() and not os.access(target, os.W_OK):
        raise ep.ExportError(f"{target} is not writable")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".atlas_write_test_", delete=True):
            pass
    except OSError as exc:
        raise ep.ExportError(f"cannot write to {parent}: {exc.strerror or exc}") from None


def _model_for(rig):
    try:
        return character.model_for(rig)
    except AtlasError as exc:
        where = rig.atlas.model_path or "the built-in body"
        raise AtlasModelError(f"cannot export '{rig.name}': its model ({where}) could not be loaded: {exc}") from None


# ---------------------------------------------------------------------------------------- sampling
class _Sampler:
    """Reads a character's parameters at the current frame, with the pose from the *evaluated*
    bones (constraints, IK, NLA and drivers count) and the global transform from the evaluated
    object (a root-bone translation becomes global translation)."""

    def __init__(self, rig, model):
        self.rig = rig
        self.model = model
        self.order = character.bone_order(rig, model)
        rest = armature_io.read_rest_matrices(rig)  # however the rig stores its rest (pose-bone order)
        self.rest = np.empty_like(rest)
        self.rest[self.order] = rest
        self.root = int(np.nonzero(model.joint_parents < 0)[0][0])
        self.warnings: set[str] = set()

    def sample(self, depsgraph) -> Params:
        model, rig = self.model, self.rig
        p = character.get_params(rig, model)
        ev = rig.evaluated_get(depsgraph)
        posed = armature_io.read_pose_matrices(ev, self.order, world=False)
        rot = local_rotations(posed, self.rest, model.joint_parents)
        p.pose = matrix_to_euler_xyz(rot)
        mw = np.array(ev.matrix_world, dtype=np.float64)
        lin = mw[:3, :3]
        s = float(np.cbrt(abs(np.linalg.det(lin))))
        r = lin / s
        if abs(s - 1.0) > 1e-5 or np.abs(r.T @ r - np.eye(3)).max() > 1e-5:
            self.warnings.add(
                f"the scale of '{rig.name}' ({s:.4g}) is not exported: ATLAS characters are in metres; "
                "the file has scale 1"
            )
            r = _orthonormal(r)
        p.global_rotation = matrix_to_euler_xyz(r)
        ell = model.skeletal_attributes(p)
        dt, _ = model.local_skeleton(ell)
        t_loc_root = model.joint_offsets[self.root] + dt[self.root]
        root_world = mw[:3, :3] @ posed[self.root, :3, 3] / s + mw[:3, 3]
        p.global_translation = root_world - r @ t_loc_root
        # bones moved by location channels (other than the root) cannot be represented: say so
        fk = model.skeleton(p).translations
        seen = (posed[:, :3, 3] @ lin.T) / s + mw[:3, 3]
        off = np.linalg.norm(fk - seen, axis=1)
        bad = [model.joint_names[j] for j in np.nonzero(off > JOINT_TOLERANCE)[0][:5]]
        if bad:
            self.warnings.add(
                f"bone locations other than the root's are not exported (moved: {', '.join(bad)}; "
                f"up to {off.max() * 1000:.1f} mm)"
            )
        return p


def _orthonormal(m: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, 2] *= d
    return u @ vt


def _scene_of(context, rig):
    """The scene and a view layer showing the character: the context's when the character is in
    it, else the first scene that holds it (its frames are what an animation export samples)."""
    scene, view_layer = context.scene, context.view_layer
    if scene is not None and view_layer is not None and rig.name in view_layer.objects:
        return scene, view_layer
    for s in rig.users_scene:
        for vl in s.view_layers:
            if rig.name in vl.objects:
                return s, vl
    raise ep.ExportError(f"'{rig.name}' is in no scene's view layer: nothing to export")


def _depsgraph(view_layer):
    view_layer.update()  # evaluated (handlers run, the live correctives are up to date)
    return view_layer.depsgraph


def _frames(scene, settings: ep.ExportSettings) -> list[int]:
    if not settings.animation:
        return [int(scene.frame_current)]
    start = scene.frame_start if settings.frame_start is None else int(settings.frame_start)
    end = scene.frame_end if settings.frame_end is None else int(settings.frame_end)
    if end < start:
        raise ep.ExportError(f"empty frame range {start}..{end}")
    return list(range(start, end + 1, max(1, int(settings.frame_step))))


def _lod_for(rig, model, settings: ep.ExportSettings) -> str:
    """The mesh to write: the settings' level of detail, else the one the character shows."""
    name = rig.atlas.lod if settings.lod is None else settings.lod
    if name in ("", "full"):
        return ""
    if name not in model.lod_names:
        if settings.lod is None:  # a character whose stored LOD its model lost: the full mesh
            return ""
        levels = ", ".join(model.lod_names) or "none"
        raise ep.ExportError(f"model '{model.name}' has no level of detail {name!r} (levels: {levels})")
    return name


def _resolve_correctives(rig, model, mode: str, warnings: list[str]) -> bool:
    a = rig.atlas
    if mode == "OFF" or not model.has_correctives:
        if mode == "ON" and not model.has_correctives:
            warnings.append(f"the model of '{rig.name}' has no pose correctives")
        return False
    if mode == "ON":
        return True
    live = bool(a.correctives)
    if not live:
        warnings.append(
            f"live pose correctives are off for '{rig.name}': exported without them, as the viewport "
            "shows it (export with correctives 'ON' to include them)"
        )
    return live


# ---------------------------------------------------------------------------------------- files
def _outputs(target: Path, settings: ep.ExportSettings) -> list[Path]:
    """Every file the exporter writes for ``target`` (a separate glTF also writes its .bin)."""
    out = [target]
    if settings.format == "GLTF" and target.suffix.lower() == ".gltf":
        out.append(target.with_suffix(".bin"))
    return out


def _move_aside(paths: list[Path]) -> dict[Path, Path]:
    backups = {}
    for p in paths:
        if p.exists():
            b = p.with_name(f".{p.name}.atlas_previous")
            os.replace(p, b)
            backups[p] = b
    return backups


def _finish_outputs(paths: list[Path], backups: dict[Path, Path], ok: bool) -> None:
    """Success: drop the previous files. Failure: remove what was written, put the previous back."""
    for p in paths:
        b = backups.get(p)
        if ok:
            if b is not None:
                b.unlink(missing_ok=True)
            continue
        p.unlink(missing_ok=True)
        for extra in p.parent.glob(f".compact_{p.name}"):  # a USD post-process cut short
            extra.unlink(missing_ok=True)
        if b is not None:
            os.replace(b, p)


# ---------------------------------------------------------------------------------------- names
@contextmanager
def _names_for_copy(ids_and_names, release):
    """Free names for the export copy: user datablocks holding them are renamed meanwhile.
    ``release()`` removes the copy (if still there) before the names go back."""
    renamed = []
    try:
        for coll, name in ids_and_names:
            db = coll.get(name)
            if db is not None:
                tmp = f"{name}.atlas_export_{os.getpid()}"
                db.name = tmp
                renamed.append((db, name))
        yield
    finally:
        release()
        for db, name in reversed(renamed):
            db.name = name


# ---------------------------------------------------------------------------------------- export
def iter_export(
    context,
    rig,
    path: str | os.PathLike,
    format: str,
    preset: str | None = None,
    **options,
) -> Iterator[tuple[float, str, ExportResult | None]]:
    """Export step by step; yields ``(fraction, message, result)`` with the result on the last step.

    Closing the generator early (Esc) removes the copy and any partial file; the character and its
    scene are exactly as before."""
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    lap = [t0]

    def mark(name: str) -> None:
        now = time.perf_counter()
        timings[name] = round(now - lap[0], 4)
        lap[0] = now

    rig = character.rig_of(rig)
    if rig is None:
        raise ep.ExportError("not an ATLAS character")
    settings = ep.export_settings(format, preset, **options)
    body = character.body_of(rig)
    if body is None:
        raise ep.ExportError(f"'{rig.name}' has no body mesh")
    model = _model_for(rig)
    target = resolve_path(path, settings, rig.name)
    check_writable(target)
    scene, view_layer = _scene_of(context, rig)
    frames = _frames(scene, settings)
    warnings: list[str] = []
    corr = _resolve_correctives(rig, model, settings.correctives, warnings)
    lod = _lod_for(rig, model, settings)
    yield 0.02, f"exporting '{rig.name}' to {target.name}", None

    sampler = _Sampler(rig, model)
    identity = sampler.sample(_depsgraph(view_layer))
    samples: list[ep.FrameSample] = []
    if not settings.animation:
        samples.append(ep.FrameSample(frames[0], identity))
    else:
        keep = (scene.frame_current, scene.frame_subframe)
        try:
            for i, f in enumerate(frames):
                scene.frame_set(f)
                samples.append(ep.FrameSample(f, sampler.sample(_depsgraph(view_layer))))
                yield 0.02 + 0.4 * (i + 1) / len(frames), f"sampled frame {f}", None
        finally:
            scene.frame_set(keep[0], subframe=keep[1])
        if not ep.check_identity_constant(model, samples):
            warnings.append(
                "the identity (shape, skeleton or attributes) is animated: the export uses the identity of "
                f"frame {scene.frame_current} for the whole range"
            )
    ep.validate_samples(model, samples)
    warnings.extend(sorted(sampler.warnings))
    mark("sample")

    plan = ep.plan_export(model, identity, samples, settings, name=rig.name, correctives_on=corr, lod=lod)
    mark("plan")
    yield 0.55, f"planned {len(plan.targets)} morph targets", None

    # Written in place (exporters store the file's own path, e.g. FBX's DocumentUrl); files that
    # were there before are moved aside and put back if anything fails, so a failed export leaves
    # the folder as it was.
    outputs = _outputs(target, settings)
    backups = _move_aside(outputs)
    copy = None
    ok = False
    try:
        rig_name, body_name, arm_name, mesh_name = rig.name, body.name, rig.data.name, body.data.name
        names = [
            (bpy.data.objects, rig_name),
            (bpy.data.objects, body_name),
            (bpy.data.armatures, arm_name),
            (bpy.data.meshes, mesh_name),
        ]
        with _names_for_copy(names, lambda: copy is not None and export_copy.remove(copy)):
            copy = export_copy.build(
                context,
                plan,
                model,
                names=(rig_name, body_name, arm_name, mesh_name),
                materials=[m for m in body.data.materials if m is not None],
                parent_mesh=settings.format != "GLTF",  # glTF: a skinned mesh node must be a root node
                fps=(scene.render.fps, scene.render.fps_base),
            )
            mark("copy")
            yield 0.7, f"writing {settings.format}", None
            writers.write(context, copy, target, settings)
            mark("write")
            export_copy.remove(copy)  # before the user's names are restored
            copy = None
            mark("cleanup")
        if settings.format == "USD":
            warnings += writers.postprocess_usd(target, plan)
            mark("postprocess")
        if not target.is_file():
            raise ep.ExportError(f"Blender's {settings.format} exporter wrote no file")
        ok = True
    finally:
        if copy is not None:
            export_copy.remove(copy)
        _finish_outputs(outputs, backups, ok)
    written = [str(p) for p in outputs if p.is_file()]
    size = sum(Path(f).stat().st_size for f in written)
    for w in warnings:
        log.warning(w)
    result = ExportResult(
        path=str(target),
        format=settings.format,
        preset=settings.preset,
        frames=plan.frames,
        bytes=size,
        seconds=time.perf_counter() - t0,
        correctives=plan.correctives_on,
        targets=dict(plan.info["targets"]),
        max_plan_error=plan.max_plan_error,
        warnings=warnings,
        timings=timings,
        files=written,
        plan=plan,
    )
    log.info("exported '%s' to %s (%.1f MB, %.2f s)", rig.name, target, size / 1e6, result.seconds)
    yield 1.0, f"wrote {target.name}", result


def export_character(
    context,
    rig,
    path: str | os.PathLike,
    format: str,
    preset: str | None = None,
    verbose: bool = False,
    **options,
) -> ExportResult:
    """Run :func:`iter_export` to the end; prints progress when ``verbose``."""
    result = None
    for frac, msg, res in iter_export(context, rig, path, format, preset, **options):
        if verbose:
            print(f"[atlas] export {int(frac * 100):3d}% {msg}", flush=True)
        if res is not None:
            result = res
    assert result is not None
    return result
