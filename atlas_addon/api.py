"""Python API of the Blender layer (documented in docs/api.md, "Blender API").

::

    import bpy
    from atlas_addon import api
    rig = api.create_human(bpy.context, preset="average_female")
    p = api.get_params(rig)
    p.shape[0] = 1.5
    p.pose = api.pose_preset(rig, "T_POSE")
    api.set_params(rig, p)
    verts = api.evaluated_vertices(rig)      # (V, 3) world space, == Model.forward(p) (live correctives on)

Every function takes the character's armature object (the mesh works too: its rig is used).
"""

from __future__ import annotations

import numbers
from pathlib import Path

import bpy
import numpy as np

from . import character
from .anim import bvh as anim_bvh
from .anim import sequence as anim_sequence
from .bridge import armature_io, mesh_io
from .core import Model, Params, default_model_path, posing
from .core import hands as core_hands
from .core import lod as core_lod
from .core.errors import AtlasError, AtlasModelError, ParamsError
from .core.fitting import FitSettings
from .core.kinds import CorrectiveTarget, Role
from .core.measure import Measurements, measure
from .core.sequence import ParamsSequence
from .drivers import identity
from .drivers.correctives import bake, evaluator
from .drivers.correctives import sink as corrective_sink
from .export import exporter
from .fit import job as fit_job
from .rig import builder, repair
from .rig import hands as rig_hands
from .rig import lod as rig_lod
from .rig import measure as rig_measure

__all__ = [
    "AtlasError",
    "apply_preset",
    "bake_correctives",
    "body_of",
    "clear_baked_correctives",
    "corrective_offsets",
    "correctives_enabled",
    "create_human",
    "evaluated_joint_matrices",
    "evaluated_vertices",
    "export_character",
    "find_characters",
    "fit_image",
    "get_params",
    "hand_pose",
    "hand_presets",
    "import_bvh",
    "iter_fit_image",
    "key_hand_pose",
    "keyframe_params",
    "load_params_sequence",
    "lod",
    "lod_names",
    "measurements",
    "mirror_hand",
    "model_of",
    "pose_preset",
    "presets",
    "problems",
    "randomize",
    "rebuild_drivers",
    "remove_character",
    "remove_orphans",
    "repair_character",
    "repair_correctives",
    "reset_params",
    "sample",
    "save_params_sequence",
    "set_correctives_enabled",
    "set_lod",
    "set_measurements",
    "set_params",
    "solve_to_targets",
    "sync_hand_sliders",
    "targets_from_current",
    "use_fit_camera",
]


def _context_scene(context_or_scene):
    if context_or_scene is None:
        return bpy.context, bpy.context.scene
    if isinstance(context_or_scene, bpy.types.Scene):
        return bpy.context, context_or_scene
    return context_or_scene, context_or_scene.scene


def _resolve(model) -> tuple[Model, str]:
    """(Model, path string to store on the character) from None / path / Model. The built-in body is
    stored as "" so characters survive add-on updates and moves."""
    if model is None:
        model = character.default_model_setting()  # the preferences' default file, or ""
        if not model:
            return character.resolve_model(""), ""
    if isinstance(model, Model):
        if model.path is None:
            raise AtlasModelError(
                "a Model built in memory cannot be stored on a character: save it to an .npz "
                "file (Model.save) and pass the path, or pass a Model loaded from a file"
            )
        path = str(Path(model.path).resolve())
        return model, "" if path == str(default_model_path().resolve()) else path
    path = str(model)
    if not path.startswith("//"):  # keep blend-relative paths; make others absolute (cwd-independent)
        path = str(Path(path).expanduser().resolve())
        if path == str(default_model_path().resolve()):
            path = ""
    return character.resolve_model(path), path


def _rig(obj):
    """The character of ``obj``, made whole first: a character saved by an older add-on is migrated,
    a linked duplicate (Alt+D) becomes a character of its own, a copy (Shift+D) gets its own identity
    stage (the UI does it from a timer; scripts get it here, before anything reads or writes it)."""
    rig = character.rig_of(obj)
    if rig is None:
        raise AtlasError(f"'{getattr(obj, 'name', obj)}' is not an ATLAS character")
    identity.ensure_character(rig)
    return rig


#: seeds are stored on the character (``Object.atlas.seed``, a Blender int: signed 32 bit)
MAX_SEED = 2**31 - 1


def _seed(seed) -> int | None:
    """``seed`` checked before anything is built or changed (a seed >= 2**31 failed only when stored,
    after the character was built; a negative one inside numpy)."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ParamsError(f"seed must be an integer, not {type(seed).__name__}", field="seed")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ParamsError(f"seed must be 0..{MAX_SEED}, not {int(seed)}", field="seed")
    return int(seed)


def create_human(
    context_or_scene=None,
    preset: str | None = None,
    model=None,
    seed: int | None = None,
    name: str = "ATLAS",
    collection=None,
    params: Params | None = None,
    report: builder.BuildReport | None = None,
    lod: str | None = None,
):
    """Create a character and return its armature object.

    preset : a name from ``Model.presets`` (None = the mean body)
    model : None (built-in / preferences default), a model file path, or a :class:`Model` loaded from a file
    seed : draw a random identity with this seed instead of a preset
    params : full parameters to apply (overrides preset/seed)
    lod : a level of detail of the model (``Model.lod_names``) for the body mesh (None = full)
    """
    seed = _seed(seed)
    context, scene = _context_scene(context_or_scene)
    m, path = _resolve(model)
    try:  # a bad LOD name fails before anything is built
        lod = core_lod.normalize_name(m, lod)
    except ValueError as exc:
        raise ParamsError(str(exc)) from None
    p = params
    if p is None and seed is not None:
        p = m.sample_params(seed)
    elif p is None and preset:
        table = m.presets
        if preset not in table:
            raise ParamsError(f"model '{m.name}' has no preset {preset!r} (presets: {', '.join(table) or 'none'})")
        p = table[preset]
    rig = builder.build_character(
        context, m, path, name=name, params=p, collection=collection, scene=scene, report=report
    )
    if preset and params is None and seed is None:
        rig.atlas.preset = preset
    if seed is not None:
        rig.atlas.seed = int(seed)
    _init_artist_controls(rig, m)
    if lod:
        rig_lod.set_lod(rig, lod)
    return rig


def _init_artist_controls(rig, model) -> None:
    """Measurement targets and hand sliders of a new character (issue 14)."""
    rig_measure.fill_targets(rig, model)
    rig_hands.fill_sliders(rig, model)


def model_of(armature) -> Model:
    return character.model_for(_rig(armature))


def body_of(armature):
    return character.body_of(_rig(armature))


def find_characters(scene=None) -> list:
    return character.iter_rigs(scene or bpy.context.scene)


def get_params(armature) -> Params:
    """All parameters of a character (float32 precision, as stored by Blender)."""
    return character.get_params(_rig(armature))


def set_params(armature, params: Params | dict, pose: bool = True, transform: bool = True) -> None:
    """Write all parameter fields (shape, expression, skeleton, attributes onto ``Object.atlas``;
    pose onto the pose bones; global rotation/translation onto the armature object).
    Shorter vectors are zero padded (``Params`` semantics).

    Every field is checked before anything is written (``Params.coerce`` + ``resolved``: types, sizes,
    finiteness; ``ParamsError`` naming the field), so a failing call leaves the character exactly as it was:
    one NaN written to a pose bone would make every evaluated vertex NaN."""
    rig = _rig(armature)
    model = character.model_for(rig)
    p = Params.coerce(params).resolved(model)  # None, strings, NaN, wrong sizes: ParamsError, nothing written
    character.set_params(rig, p, model, pose=pose, transform=transform)


def reset_params(
    armature, groups=("shape", "expression", "skeleton", "attributes", "pose"), subgroup: str = ""
) -> None:
    """Zero parameter groups (shape, expression, skeleton, attributes, pose, transform); ``subgroup``
    limits expression/attributes to one UI group. Unknown groups raise :class:`ParamsError`."""
    character.reset_params(_rig(armature), groups, subgroup)


def keyframe_params(armature, frame: float, identity: bool = False) -> int:
    """Keyframe the character's current parameters at ``frame``: every joint rotation, the object's
    location and rotation and the expressions (and with ``identity`` the shape, skeleton latents and
    attributes). Returns the number of keyframes written."""
    return character.keyframe_params(_rig(armature), frame, identity)


def evaluated_vertices(armature, depsgraph=None, world: bool = True) -> np.ndarray:
    """(V, 3) float64 vertices of the evaluated body mesh (drivers, shape keys, armature), world space."""
    rig = _rig(armature)
    body = character.body_of(rig)
    if body is None:
        raise AtlasError(f"'{rig.name}' has no body mesh")
    dg = depsgraph or bpy.context.evaluated_depsgraph_get()
    return mesh_io.evaluated_vertices(body, dg, world=world)


def evaluated_joint_matrices(armature, depsgraph=None, world: bool = True) -> np.ndarray:
    """(J, 4, 4) evaluated bone matrices in joint order (``matrix_world @ pose_bone.matrix``)."""
    rig = _rig(armature)
    model = character.model_for(rig)
    dg = depsgraph or bpy.context.evaluated_depsgraph_get()
    ev = rig.evaluated_get(dg)
    return armature_io.read_pose_matrices(ev, character.bone_order(rig, model), world=world)


def presets(armature_or_model=None) -> dict[str, Params]:
    if armature_or_model is None:
        return character.resolve_model("").presets
    if isinstance(armature_or_model, Model):
        return armature_or_model.presets
    return model_of(armature_or_model).presets


def sample(armature, seed: int | None = None, temperature: float = 1.0) -> Params:
    """A random identity (skeleton + shape latents) from the character's model prior (not applied)."""
    return model_of(armature).sample_params(seed, temperature)


def randomize(armature, seed: int | None = None, temperature: float = 1.0, keep_pose: bool = True) -> Params:
    """Apply a random identity; expressions, attributes, pose and transform are kept."""
    rig = _rig(armature)
    seed = _seed(seed)
    model = character.model_for(rig)
    p = character.get_params(rig)
    r = model.sample_params(seed, temperature).resolved(model)
    p.skeleton, p.shape = r.skeleton, r.shape
    if not keep_pose:
        p.pose[:] = 0
    character.set_params(rig, p, model)
    if seed is not None:
        rig.atlas.seed = int(seed)
    rig.atlas.preset = ""
    return p


def apply_preset(armature, name: str) -> Params:
    """Apply a named preset's identity (skeleton, shape, attribute offsets); pose/expression kept."""
    rig = _rig(armature)
    model = character.model_for(rig)
    table = model.presets
    if name not in table:
        raise ParamsError(f"model '{model.name}' has no preset {name!r} (presets: {', '.join(table) or 'none'})")
    pr = table[name].resolved(model)
    p = character.get_params(rig)
    p.skeleton, p.shape, p.skeletal_attributes = pr.skeleton, pr.shape, pr.skeletal_attributes
    character.set_params(rig, p, model)
    rig.atlas.preset = name
    return p


def pose_preset(armature, kind: str = "T_POSE") -> np.ndarray:
    """Pose (J, 3) of a preset (REST, A_POSE, T_POSE, DEMO) for the character's current skeleton (not applied)."""
    rig = _rig(armature)
    model = character.model_for(rig)
    return posing.pose_preset(model, character.get_params(rig, model), kind)


def measurements(armature) -> Measurements:
    """The 14 body measurements (m; ``.cm()``) of the character's identity in its rest pose: lengths
    (height, arm span, leg length, shoulder width, crotch height, inseam) and tape-measure girths
    (chest, under-bust, waist, hip, thigh, calf, upper arm, neck); see docs/artist_controls.md."""
    rig = _rig(armature)
    model = character.model_for(rig)
    return measure(model, character.get_params(rig, model))


def rebuild_drivers(armature) -> int:
    return builder.rebuild_drivers(_rig(armature))


# ------------------------------------------------------------------ pose correctives
def set_correctives_enabled(armature, on: bool) -> None:
    """Switch the live pose correctives of a character on or off (off = corrective key zeroed)."""
    rig = _rig(armature)
    rig.atlas.correctives = bool(on)
    evaluator.evaluate_now(rig)


def correctives_enabled(armature) -> bool:
    rig = _rig(armature)
    return bool(rig.atlas.has_correctives and rig.atlas.correctives and not rig.atlas.correctives_baked)


def corrective_offsets(armature, depsgraph=None):
    """(V, 3) rest-space corrective offsets currently applied to the character (zeros when off),
    or None if its model has no correctives. Forces an up-to-date evaluation."""
    return evaluator.evaluate_now(_rig(armature), depsgraph)


def bake_correctives(armature, frame_start: int, frame_end: int, step: int = 1, verbose: bool = False):
    """Bake the live correctives of a frame range into keyframed shape keys (see docs/correctives.md)."""
    return bake.bake(_rig(armature), frame_start, frame_end, step, verbose=verbose)


def repair_correctives(armature) -> bool:
    """(Re)create the fast live-corrective sink of a character (after Shift+D or a deleted helper).
    Returns True if the character now uses it."""
    return evaluator.repair(_rig(armature))


def clear_baked_correctives(armature) -> int:
    return bake.clear_baked(_rig(armature))


# ------------------------------------------------------------------ export
def export_character(
    armature,
    path,
    format: str = "FBX",
    preset: str | None = None,
    context=None,
    verbose: bool = False,
    **options,
) -> exporter.ExportResult:
    """Write the character for an animation pipeline (docs/export.md).

    format : 'FBX', 'GLTF' (.glb / .gltf) or 'USD' (.usdc / .usda / .usd)
    preset : 'UNITY', 'UNREAL' (FBX), 'WEB' (glTF), 'USD'; None = the format's default
    path : a file, or a folder (the preset names the file ``{character}{suffix}.{ext}``)
    options : ``animation`` (bool), ``frame_start``/``frame_end``/``frame_step``, ``correctives``
        ('AUTO' = as the character shows them, 'ON', 'OFF'), ``exact``, ``expressions``,
        ``shape_targets``, ``usd_points``, ``threshold``

    The character is never modified. Raises ``ExportError`` (an ``AtlasError``) for bad settings or
    an unwritable path, ``AtlasModelError`` when the character's model cannot be loaded."""
    return exporter.export_character(
        context or bpy.context, _rig(armature), path, format, preset, verbose=verbose, **options
    )


# ------------------------------------------------------------------ animation in (docs/animation.md)
def import_bvh(
    armature,
    path,
    mapping=None,
    frame_start: int = 1,
    scale_root: bool = True,
    *,
    frames: tuple[int, int] | None = None,
    rate: str = "RESAMPLE",
    axes: str = "AUTO",
    unit: float | None = None,
    extend_scene: bool = True,
    bake: bool = True,
    verbose: bool = False,
) -> anim_bvh.BvhImportResult:
    """Retarget a BVH file onto a character as a new action, then bake its pose correctives.

    mapping : None (the best built-in map), "atlas", "cmu", "mixamo", a JSON map file, a dict or a JointMap
    frame_start : scene frame of the first imported frame
    scale_root : scale root motion by the leg-length ratio (else only convert units)
    frames : (first, last) BVH frames (1-based, inclusive); rate : "RESAMPLE" | "FRAMES" | "SET_SCENE"
    axes : "AUTO" | "Y" (Y up, facing +Z) | "Z" (Z up, facing −Y); unit : metres per BVH unit
    bake : bake the live pose correctives over the imported range (models with correctives)

    Returns the import report (mapped / unmapped joints, frame range, root scaling, warnings). On any
    error the character is left as it was.
    """
    rig = _rig(armature)
    opts = anim_bvh.BvhImportOptions(
        mapping=mapping,
        frame_start=int(frame_start),
        scale_root=bool(scale_root),
        source_frames=frames,
        rate=rate,
        axes=axes,
        unit=unit,
        extend_scene=extend_scene,
    )
    result = anim_bvh.import_bvh(rig, path, opts, verbose=verbose)
    if bake and rig.atlas.has_correctives:
        try:
            result.baked_keys = bake_correctives(rig, result.frame_start, result.frame_end, verbose=verbose).keys
        except Exception:
            result.undo()
            raise
    return result


def load_params_sequence(
    armature,
    path,
    identity: bool = True,
    allow_other_model: bool = False,
    frame_start: int | None = None,
    set_scene_rate: bool = False,
) -> anim_sequence.SequenceLoadResult:
    """Key an ATLAS parameter sequence (.npz / .json, docs/animation.md) onto a character as a new
    action. ``identity=False`` keeps the character's own shape/skeleton/attributes."""
    return anim_sequence.load_params_sequence(
        _rig(armature), path, identity, allow_other_model, frame_start, set_scene_rate
    )


def save_params_sequence(armature, path, frame_start: int, frame_end: int, identity: bool = True) -> ParamsSequence:
    """Write the character's parameters at every frame of ``frame_start..frame_end`` to a sequence
    file (.npz or .json by suffix); returns the sequence written."""
    return anim_sequence.save_params_sequence(_rig(armature), path, frame_start, frame_end, identity)


# ------------------------------------------------------------------ health and clean-up
def problems(armature) -> list[str]:
    """What is broken on a character ([] when whole); the handlers report each problem once."""
    rig = _rig(armature)
    out = character.problems(rig, character.model_for(rig))
    body = character.body_of(rig)
    if body is not None and rig.atlas.has_correctives and rig.atlas.corrective_target == CorrectiveTarget.NODES:
        helper = corrective_sink.helper_problem(rig, body)
        if helper is not None and helper != "foreign":
            out.append(helper)
    return out


def repair_character(armature) -> list[str]:
    """Rebuild what is missing or wrong (body pointer, Armature modifier, shape keys and drivers,
    corrective helper); returns what was repaired. Raises AtlasModelError for what needs a new character."""
    return repair.repair_character(_rig(armature))


def remove_character(armature) -> int:
    """Delete a character: its armature, body, identity stage, corrective helper and their data
    (other objects parented to it are kept). Returns the number of datablocks removed."""
    rig = _rig(armature)
    objs = [rig, *[c for c in rig.children if c.atlas.role in (Role.BODY, Role.HELPER, Role.STAGE)]]
    data = list(
        {o.data.session_uid: o.data for o in objs if o.data is not None}.values()
    )  # the stage shares the body's
    n = 0
    for o in objs:
        bpy.data.objects.remove(o)
        n += 1
    for d in data:
        if d.users == 0:
            getattr(bpy.data, "armatures" if isinstance(d, bpy.types.Armature) else "meshes").remove(d)
            n += 1
    return n + remove_orphans()


def remove_orphans() -> int:
    """Remove what deleted characters left behind (hidden corrective helpers and identity stages, their
    meshes, unused body meshes). The UI does it after deletions and every file load does it; scripts call this."""
    return corrective_sink.remove_orphans()


# ------------------------------------------------------------------ artist controls (issue 14)
# Body by measurements, hand poses and levels of detail. Blender parts in atlas_addon/rig/
# (measure.py, hands.py, lod.py); the maths in atlas_addon/core/ (measure/, hands.py, lod.py).


def set_measurements(armature, unit: str = "cm", hold=None, **targets):
    """Solve the character to measurement targets and apply the new identity; returns the
    :class:`~atlas_addon.core.measure.SolveReport` (``.all_reached``, ``.targets[name].shortfall``,
    ``.lines()``).

    ``api.set_measurements(rig, height=180, waist=78)`` — values in ``unit`` ("cm" default, or "m");
    names from ``atlas_addon.core.measure.MEASUREMENT_NAMES``. Lengths are met through the skeleton,
    girths through the surface shape, everything else stays close to the current identity and
    inside ±3σ of the prior; ``hold`` ("girths", "all" or names) keeps untargeted measurements.
    Pose, expressions and transform are kept. Raises ParamsError for unknown names or bad values.
    """
    scale = {"cm": 0.01, "m": 1.0, "mm": 0.001}.get(unit)
    if scale is None:
        raise ParamsError(f"unit must be 'cm', 'm' or 'mm', got {unit!r}")
    rig = _rig(armature)
    for k, v in targets.items():  # None, "180", 1j, arrays: a ParamsError, not float()'s TypeError
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ParamsError(f"{k}: target must be a number, got {v!r}")
    return rig_measure.solve(rig, {k: float(v) * scale for k, v in targets.items()}, hold=hold)


def solve_to_targets(armature):
    """Solve to the targets stored on the character (the Measurements panel: ticked targets, cm,
    and its "Keep" setting); returns the SolveReport."""
    rig = _rig(armature)
    rig_measure.fill_targets(rig, character.model_for(rig))
    return rig_measure.solve(rig)


def targets_from_current(armature, only_unused: bool = False) -> None:
    """Set the stored measurement targets to the character's current measurements."""
    rig_measure.targets_from_current(_rig(armature), only_unused)


def hand_presets() -> tuple[str, ...]:
    """Names of the hand-pose presets."""
    return core_hands.PRESETS


def hand_pose(armature, side: str, name_or_coeffs, amount: float = 1.0, key: bool = False, frame=None) -> np.ndarray:
    """Pose one hand ("left"/"right") with a preset name (:func:`hand_presets`) or hand-basis
    coefficients (the model's ``hand_pca`` block; unit = one standard deviation), blended from the
    current pose by ``amount``. Writes the finger bones (``key=True`` keyframes them at ``frame``,
    default the current frame); live correctives follow. Returns the full pose (J, 3)."""
    return rig_hands.apply(_rig(armature), side, name_or_coeffs, amount, keyframe=key, frame=frame)


def key_hand_pose(armature, side: str, frame=None) -> int:
    """Keyframe the rotations of one hand's bones; returns the number of bones keyed."""
    return rig_hands.key(_rig(armature), side, frame)


def mirror_hand(armature, source: str = "left", key: bool = False) -> np.ndarray:
    """Copy one hand's pose onto the other, mirrored (the model's mirror rule); returns the pose."""
    return rig_hands.mirror(_rig(armature), source, keyframe=key)


def sync_hand_sliders(armature) -> None:
    """Set both hands' basis sliders to the closest fit of their current pose (no bone writes)."""
    rig = _rig(armature)
    model = character.model_for(rig)
    rig_hands.fill_sliders(rig, model)
    for side in ("left", "right"):
        rig_hands.sync_sliders(rig, side, model)


def lod_names(armature_or_model=None) -> list[str]:
    """The levels of detail of a character's model (or a Model / the built-in body)."""
    if armature_or_model is None:
        return list(character.resolve_model("").lod_names)
    if isinstance(armature_or_model, Model):
        return list(armature_or_model.lod_names)
    return list(model_of(armature_or_model).lod_names)


def lod(armature) -> str:
    """The character's current level of detail ("" = the full mesh)."""
    return _rig(armature).atlas.lod


def set_lod(armature, name: str | None) -> None:
    """Switch the body mesh to a level of detail of the model (``None``/""/"full" = the full mesh).
    The LOD mesh deforms like the full body through the model's barycentric vertex map: shape keys,
    skin weights, UVs and live correctives are all mapped; exports see the LOD mesh."""
    rig_lod.set_lod(_rig(armature), name)


# ------------------------------------------------------------------ single-image fitting (issue 12)
def iter_fit_image(
    armature=None,
    image: str = "",
    mask: str | None = None,
    keypoints: str | None = None,
    focal_px: float | None = None,
    settings=None,
    scene=None,
    name: str = "ATLAS",
):
    """Step generator of :func:`fit_image`: yields ``core.fitting.FitProgress``, returns the
    ``FitResult``. Nothing is written before the last step; closing the generator cancels."""
    scene = scene or bpy.context.scene
    if armature is not None:
        rig = _rig(armature)
        model = character.model_for(rig)
        start = character.get_params(rig, model)
        model_arg = None
    else:
        rig, start = None, None
        model, path = _resolve(None)
        model_arg = path or None
    job = fit_job.prepare(fit_job.FitRequest(image, mask, keypoints, focal_px), start)
    if settings is None:
        settings = FitSettings.for_photos()
    job = yield from fit_job.iter_fit_image(model, job, settings)
    if rig is None:
        rig = create_human(scene, model=model_arg, params=job.result.params, name=name)
    fit_job.apply_result(scene, rig, job, model)
    job.result.applied_to = rig
    return job.result


def fit_image(
    armature=None,
    image: str = "",
    mask: str | None = None,
    keypoints: str | None = None,
    focal_px: float | None = None,
    settings=None,
    scene=None,
    progress=None,
):
    """Fit a character to one photo (see docs/fitting.md) and return the ``core.fitting.FitResult``.

    armature : the character to fit (None = a new character with the default model)
    image, mask, keypoints : file paths (mask and keypoints optional; without keypoints the optional
        MediaPipe detector runs and its mask is used when no mask is given)
    focal_px : focal length in pixels (None = estimate); see ``core.fitting.focal_mm_to_px``
    settings : ``core.fitting.FitSettings`` (default: ``FitSettings.for_photos()``, tolerant of clothing)
    progress : optional callable receiving each ``FitProgress``

    On success the character carries the fitted shape, skeleton latents, pose and global transform
    (expression kept), ``ATLAS_fit_camera`` matches the photo (``result.applied_to`` is the rig).
    Bad inputs raise ``FitError`` subclasses and change nothing.
    """
    gen = iter_fit_image(armature, image, mask, keypoints, focal_px, settings, scene)
    try:
        while True:
            step = next(gen)
            if progress is not None:
                progress(step)
    except StopIteration as stop:
        return stop.value


def use_fit_camera(armature, scene=None):
    """Make the character's ``ATLAS_fit_camera`` the scene camera with the photo's resolution."""
    return fit_job.use_fit_camera(scene or bpy.context.scene, _rig(armature))
