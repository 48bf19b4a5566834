"""Live sparse non-linear pose correctives, evaluated on every pose change (paper §3.3).

Mechanism (one corrective shape key per character, rewritten from numpy):

* ``depsgraph_update_pre`` / ``frame_change_pre`` **predict** the pose before Blender evaluates:
  from the rig's own rotation channels (interactive posing) or from its action's f-curves at the
  new frame (playback, renders). The corrective is written before the evaluation, so the mesh is
  evaluated once.
* ``depsgraph_update_post`` / ``frame_change_post`` **verify** against the evaluated pose (pose-bone
  matrices, so constraints, IK, NLA and drivers count). Only if the evaluated pose differs from the
  prediction (feature change > 1e-5) is the key rewritten, which makes Blender run its second
  evaluation pass at once. Correctness never depends on the prediction.
* Work per character is incremental (:class:`atlas_addon.core.live.LiveCorrectives`): a group of
  the sparse network is recomputed only when one of its input joints changed; nothing is written
  when no character's pose changed.
* Handlers are ``@persistent``, re-entrancy guarded, never raise into Blender (one log line per
  character and problem) and keep no Blender references: their runtime caches are BLEND caches of
  :mod:`atlas_addon.core.caches` (keyed by ``session_uid``, dropped on load, undo and redo by the
  registration's reset handler). The persistent state (the on/off switch and the parameters) lives
  on the armature object (``Object.atlas``).
* Writes during a render from the UI happen only with *Render › Lock Interface* on (Blender
  renders frames on another thread); background renders always write.
"""

from __future__ import annotations

import logging

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ... import character
from ...bridge import anim_io, armature_io
from ...bridge import corrective_io as cio
from ...core import caches, naming
from ...core import lod as core_lod
from ...core.kinds import CorrectiveTarget, Role
from ...core.live import LiveCorrectives
from ...core.rotation import channel_rotations
from ...log import get_logger, log_once
from .. import duplicates, handlers
from . import sink

log = get_logger(__name__)

#: feature changes below this (≈ 1e-5 rad) do not trigger a rewrite
VERIFY_TOLERANCE = 1e-5


class _Entry:
    """Runtime cache of one character (derived data only; rebuilt whenever in doubt)."""

    def __init__(self, rig, body, model):
        self.names = tuple(pb.name for pb in rig.pose.bones)
        self.live = LiveCorrectives(model, self.names)
        self.model = model
        self.mesh_name = body.data.name
        self.lod = _lod_of(rig, model)  # None: the full mesh; else offsets are mapped onto the LOD
        self.num_vertices = model.num_vertices if self.lod is None else self.lod.num_vertices
        self.buf = np.empty(len(self.names) * 16, dtype=np.float32)
        self.probe = np.empty(len(self.names) * 16, dtype=np.float32)  # cheap "did the pose change" reads
        self.basis = np.empty(self.num_vertices * 3, dtype=np.float32)
        self.out = np.empty(self.num_vertices * 3, dtype=np.float32)
        self.dirty = True  # force a write on the next evaluation
        self.nonzero = True  # the key may hold non-zero offsets
        self.fcurves: tuple | None = None  # (signature, [(kind, bone indices, component indices, fcurves)])
        self.predictable: tuple | None = None  # (signature, bool): cached _rig_is_predictable
        self.modes: tuple[str, ...] | None = None  # cached pose-bone rotation modes
        self.helper_name = ""  # nodes sink in use ("" = shape-key sink)
        self.writes = 0
        self.predicted = 0
        self.verified_rewrites = 0
        self.groups_recomputed = 0  # groups recomputed by the last update that did work
        self.fresh = False  # predicted in this update from channels that alone define the pose: no verify
        self.constraints = -1  # bone constraint count when ``predictable`` was computed


ENTRIES = caches.cache("live_correctives", caches.Lifetime.BLEND, "evaluator state per rig session_uid")
_REPAIR = caches.cache("pending_repairs", caches.Lifetime.BLEND, "rig name per session_uid of a queued sink repair")


class _Sweep:  # deleted characters: their orphaned helpers are swept from a timer
    objects = -1  # object count at the last verify pass (a drop = something was deleted)
    sweep_queued = False


def clear_memos(rig=None) -> None:
    """Forget the remembered full evaluations (``CorrectiveState`` memo) of one character, or of all
    (memory; benchmarks that measure a first playback pass)."""
    entries = ENTRIES.values() if rig is None else [e for e in (ENTRIES.get(rig.session_uid),) if e is not None]
    for e in entries:
        e.live.state.clear_memo()


def mark_dirty() -> None:
    for e in ENTRIES.values():
        e.dirty = True
        e.live.reset()


# ---------------------------------------------------------------------------------------- lookup
_scene_rigs = character.scene_rigs


def _entry(rig):
    """(entry, body, key, corrective key block) of an active character, or None."""
    a = rig.atlas
    if not a.has_correctives:
        return None

    body = character.body_of(rig)
    if body is None:
        return _off(rig, "body", "it has no body mesh")
    key = body.data.shape_keys
    if key is None:
        return _off(rig, "key", "its body has no shape keys")
    if duplicates.foreign_owner(rig, body) is not None:
        _schedule_repair(rig)  # a linked duplicate: never write into a Key another character owns
        return None
    if not any(m.type == "ARMATURE" and m.object == rig for m in body.modifiers):
        _report(rig, "armature", "its body has no Armature modifier deforming it with this rig")
    kb = key.key_blocks.get(naming.CORRECTIVE_KEY)
    basis = key.key_blocks.get(naming.BASIS_KEY)
    if kb is None or basis is None:
        return _off(rig, "keys", "its body lost the Basis or the corrective shape key")
    uid = rig.session_uid
    e = ENTRIES.get(uid)
    if (
        e is None
        or e.mesh_name != body.data.name
        or len(rig.pose.bones) != len(e.names)
        or len(cio.key_points(kb)) != e.num_vertices
    ):
        model = character.model_for(rig)
        if model.correctives is None:
            return None
        expected = _expected_vertices(rig, model)  # the model's, or its level of detail's (rig.atlas.lod)
        if expected != len(cio.key_points(kb)):
            return _off(rig, "vertices", f"its body has {len(cio.key_points(kb))} vertices, its model {expected}")
        try:
            e = _Entry(rig, body, model)
        except KeyError as exc:  # a bone the model does not know (or one missing)
            return _off(rig, "bones", f"its bones do not match its model ({exc})")
        _resolve_sink(rig, body, e)
        ENTRIES[uid] = e
    elif e.helper_name and not _helper_ok(rig, body, e):
        _resolve_sink(rig, body, e)
        e.dirty = True
    return e, body, key, kb, basis


def _helper_ok(rig, body, e) -> bool:
    h = rig.atlas.corrective_helper
    return (
        h is not None
        and h.name == e.helper_name
        and h.parent == rig
        and sink.MODIFIER in body.modifiers
        and len(h.data.vertices) == e.num_vertices
    )


def _report(rig, kind: str, problem: str, what: str = "") -> None:
    """Tell the user once per character and problem (the handlers run on every update)."""
    log_once(
        log,
        f"health:{rig.name}:{kind}",
        f"ATLAS '{rig.name}': {problem}{what}; use Repair Character (api.repair_character)",
        level=logging.WARNING,
    )


def _off(rig, kind: str, problem: str) -> None:
    """Live correctives cannot run on this character: say so once and leave it alone (no entry)."""
    _report(rig, kind, problem, ": its live pose correctives are off")
    ENTRIES.pop(rig.session_uid, None)


def _resolve_sink(rig, body, e) -> None:
    """Pick the nodes sink if the character owns a valid helper, else the shape-key sink. A body whose
    modifier points at another character's helper (a Shift+D copy) is disconnected from it and
    queued for repair, so it never shows someone else's correctives."""
    if rig.atlas.corrective_target == CorrectiveTarget.SHAPE_KEY:
        e.helper_name = ""
        return
    problem = sink.helper_problem(rig, body)
    helper = rig.atlas.corrective_helper if problem is None else None
    e.helper_name = helper.name if helper is not None else ""
    if problem is not None and problem != "foreign":  # a Shift+D copy is expected, not a problem
        _report(rig, "helper", problem, ": its live pose correctives use the shape-key sink (exact, slower)")
    if helper is None:
        mod = sink.modifier(body)
        if mod is not None and mod.node_group is not None:
            try:
                ident = sink.input_identifier(mod.node_group)
                if mod[ident] is not None:
                    mod[ident] = None
            except (KeyError, RuntimeError):
                pass
        _schedule_repair(rig)


def _schedule_repair(rig) -> None:
    """Make a linked duplicate independent and create/repair a character's nodes sink, from a timer
    (never inside a depsgraph handler)."""
    uid, rig_name = rig.session_uid, rig.name
    if uid in _REPAIR or bpy.app.background:
        return  # background scripts: the shape-key sink works; api.repair_correctives() upgrades
    _REPAIR[uid] = rig_name

    def run():
        _REPAIR.pop(uid, None)
        rig = bpy.data.objects.get(rig_name)
        if rig is not None and rig.type == "ARMATURE" and rig.atlas.role == Role.RIG:
            try:
                duplicates.make_independent(rig)
                repair(rig)
            except Exception:  # noqa: BLE001
                log_once(log, f"repair:{rig_name}", f"ATLAS correctives: could not repair '{rig_name}'", exc_info=True)
        return

    bpy.app.timers.register(run, first_interval=0.0)


def set_target(rig, target: str) -> None:
    """Switch a character between the nodes sink and the shape-key sink (called from the property
    update, outside the handlers): the sink being left is zeroed, the next update writes the other."""

    body = character.body_of(rig)
    if body is None:
        return
    if target == CorrectiveTarget.NODES:
        sink.ensure(rig)  # also zeroes the corrective shape key
    else:
        helper = sink.helper_of(rig, body)
        if helper is not None:
            sink.write_nodes(helper, np.zeros(len(helper.data.vertices) * 3, dtype=np.float32))
    ENTRIES.pop(rig.session_uid, None)
    rig.update_tag()


def forget(rig) -> None:
    """Drop a character's runtime state (after its data was rebuilt): the next update starts fresh."""
    ENTRIES.pop(rig.session_uid, None)


def repair(rig) -> bool:
    """(Re)create the fast nodes sink of a character; True if it now uses it."""
    ok = sink.ensure(rig)
    ENTRIES.pop(rig.session_uid, None)
    return ok


def _may_write(scene, depsgraph) -> bool:
    return handlers.may_write(scene, depsgraph, log, "render-lock", "correctives are not written")


# ---------------------------------------------------------------------------------------- LODs
def _lod_of(rig, model):
    """The :class:`~atlas_addon.core.lod.LodMesh` of the character's body, or None (full mesh)."""
    name = rig.atlas.lod
    if not name or name not in model.lod_names:
        return None
    return core_lod.lod_mesh(model, name)


def _expected_vertices(rig, model) -> int:
    return character.expected_vertices(rig, model)


def _mapped(e: _Entry, delta: np.ndarray | None) -> np.ndarray | None:
    """Full-resolution offsets (V, 3) -> the body's vertices (the LOD's barycentric map)."""
    if delta is None or e.lod is None:
        return delta
    return e.lod.map(delta)


# ---------------------------------------------------------------------------------------- write
def _write(e: _Entry, key, kb, basis_kb, delta: np.ndarray | None, rig=None) -> None:
    delta = _mapped(e, delta)
    helper = rig.atlas.corrective_helper if (rig is not None and e.helper_name) else None
    if helper is not None:
        if delta is None:
            e.out[:] = 0.0
        else:
            e.out[:] = delta.reshape(-1)
        sink.write_nodes(helper, e.out)
    else:
        cio.read_key_coordinates(basis_kb, e.basis)
        if delta is None:
            e.out[:] = e.basis
        else:
            np.add(e.basis, delta.reshape(-1), out=e.out, casting="unsafe")
        cio.write_key_coordinates(key, kb, e.out)
    e.nonzero = delta is not None and bool(np.any(delta))
    e.dirty = False
    e.writes += 1


def _apply(rig, e, key, kb, basis_kb, result, force: bool) -> bool:
    """Write ``e.live.delta`` if ``result`` says it changed (or when forced). True if written."""
    if e.live.state.last_groups_recomputed:
        e.groups_recomputed = e.live.state.last_groups_recomputed
    if not rig.atlas.correctives or rig.atlas.correctives_baked:
        if e.nonzero or e.dirty:
            _write(e, key, kb, basis_kb, None, rig)  # switched off: corrective zeroed
            return True
        return False
    if result is not None or force:
        _write(e, key, kb, basis_kb, e.live.delta, rig)
        return True
    return False


# ---------------------------------------------------------------------------------------- predict
def _tolerance(e: _Entry) -> float:
    """Feature changes below 1e-5 are noise between the two pose sources (channels vs evaluated
    matrices, both float32); ignoring them keeps the key from flip-flopping. 0 when dirty."""
    return 0.0 if e.dirty else VERIFY_TOLERANCE


def _rig_is_predictable(rig) -> bool:
    """True if the rotation channels alone define the pose (no constraints, NLA or rotation drivers)."""
    for pb in rig.pose.bones:
        if len(pb.constraints):
            return False
    ad = rig.animation_data
    if ad is None:
        return True
    if len(ad.nla_tracks) and not ad.use_tweak_mode and any(not t.mute for t in ad.nla_tracks):
        return False
    if ad.action is not None and (ad.action_influence != 1.0 or ad.action_blend_type != "REPLACE"):
        return False
    return all(".rotation_" not in d.data_path for d in ad.drivers)


def _rotation_fcurves(rig, e: _Entry):
    ad = rig.animation_data
    if ad is None or ad.action is None:
        return []
    fcs = anim_io.fcurves(ad) or ()
    sig = (ad.action.session_uid, len(fcs))
    if e.fcurves is not None and e.fcurves[0] == sig:
        return e.fcurves[1]
    index = {n: i for i, n in enumerate(e.names)}
    found = []
    for fc in fcs:
        path = fc.data_path
        if not path.startswith('pose.bones["') or ".rotation_" not in path:
            continue
        name, _, prop = path[len('pose.bones["') :].partition('"].')
        bone = index.get(bpy.utils.unescape_identifier(name))
        if bone is None or fc.mute:
            continue
        kind = {"rotation_euler": 0, "rotation_quaternion": 1, "rotation_axis_angle": 2}.get(prop)
        if kind is not None:
            found.append((bone, kind, fc.array_index, fc))
    # grouped per channel kind: (bone indices, component indices, f-curves), so a frame evaluates
    # every curve in one comprehension and writes the values in one assignment
    groups = []
    for kind in range(3):
        part = [f for f in found if f[1] == kind]
        if part:
            bones = np.array([f[0] for f in part], dtype=np.int64)
            comps = np.array([f[2] for f in part], dtype=np.int64)
            groups.append((kind, bones, comps, [f[3] for f in part]))
    e.fcurves = (sig, groups)
    return groups


def _animation_signature(rig) -> tuple:
    ad = rig.animation_data
    if ad is None:
        return (None,)
    act = ad.action
    return (
        act.session_uid if act is not None else None,
        len(ad.drivers),
        len(ad.nla_tracks),
        ad.action_influence,
        ad.action_blend_type,
        ad.use_tweak_mode,
    )


def _predictable(rig, e: _Entry) -> bool:
    """Cached :func:`_rig_is_predictable`. A stale answer costs only speed (the verify pass corrects
    a wrong prediction and then drops this cache), never correctness."""
    sig = _animation_signature(rig)
    if e.predictable is None or e.predictable[0] != sig:
        e.predictable = (sig, _rig_is_predictable(rig))
        e.constraints = _constraint_count(rig)
        e.modes = None
    return e.predictable[1]


def _constraint_count(rig) -> int:
    """Bone constraints of a rig (~30 µs for 77 bones): a change makes a cached prediction stale."""
    return sum(len(pb.constraints) for pb in rig.pose.bones)


def _channel_rotations(rig, e: _Entry, frame: float | None) -> np.ndarray | None:
    """Host-order local rotations from the rotation channels (f-curves at ``frame`` override), by
    :func:`~atlas_addon.core.rotation.channel_rotations` (the conversion parameter reading uses)."""
    pbs = rig.pose.bones
    n = len(pbs)
    eul, quat, aa = armature_io.read_rotation_channels(rig)
    if frame is not None:
        for kind, bones, comps, fcs in _rotation_fcurves(rig, e):
            (eul, quat, aa)[kind][bones, comps] = [fc.evaluate(frame) for fc in fcs]
    if e.modes is None or len(e.modes) != n:
        e.modes = tuple(pb.rotation_mode for pb in pbs)
    try:
        return channel_rotations(e.modes, eul, quat, aa)
    except ValueError:  # a rotation mode this Blender has and we do not know: verify pass only
        return None


def _predict(scene, depsgraph, frame_change: bool) -> None:
    if not _may_write(scene, depsgraph):
        return
    frame = scene.frame_current + scene.frame_subframe if frame_change else None
    for rig in _scene_rigs(scene):
        try:
            if not frame_change and _pose_unchanged(rig):
                continue  # the common case of every other character in the scene: nothing to do
            got = _entry(rig)
            if got is None:
                continue
            e, _body, key, kb, basis_kb = got
            if not rig.atlas.correctives or rig.atlas.correctives_baked:
                _apply(rig, e, key, kb, basis_kb, None, False)
                continue
            if not _predictable(rig, e):
                continue
            animated = rig.animation_data is not None and rig.animation_data.action is not None
            if frame_change and not animated:
                continue  # a frame change does not move a static rig
            if animated and not frame_change:
                # the original channels may still hold the previous frame's values: verify only
                continue
            if frame_change:
                rot = _channel_rotations(rig, e, frame)
                if rot is None:
                    continue
                result = e.live.update_rotations(rot[e.live.order], tolerance=_tolerance(e))
            else:
                cio.read_bone_matrices(rig, "matrix_basis", e.buf)
                result = e.live.update_from_host(e.buf, tolerance=_tolerance(e), basis=True)
            if _apply(rig, e, key, kb, basis_kb, result, e.dirty):
                e.predicted += 1
            e.fresh = True  # predictable and up to date: the verify pass of this update is skipped
        except Exception as exc:  # noqa: BLE001 - never raise into Blender
            log_once(
                log,
                f"predict:{rig.name}:{type(exc).__name__}",
                f"ATLAS correctives: prediction failed for '{rig.name}': {exc}",
                exc_info=True,
            )


def _schedule_sweep() -> None:
    """Deleted characters leave their hidden helper behind: remove orphans from a timer (cheap check
    here, the work outside the handler). Background scripts: ``api.remove_orphans()``, and every
    file load sweeps too (registration)."""
    n = len(bpy.data.objects)
    dropped = 0 <= n < _Sweep.objects
    _Sweep.objects = n
    if not dropped or _Sweep.sweep_queued or bpy.app.background:
        return
    _Sweep.sweep_queued = True

    def run():
        _Sweep.sweep_queued = False
        try:
            sink.remove_orphans()
        except Exception:  # noqa: BLE001
            log_once(log, "sweep", "ATLAS: could not remove the helpers of deleted characters", exc_info=True)

    bpy.app.timers.register(run, first_interval=0.0)


def _pose_unchanged(rig) -> bool:
    """True if a clean, predictable, unanimated character's rotation channels are what it last
    evaluated: one ``foreach_get`` and a comparison instead of the full lookup (:func:`_entry`)."""
    e = ENTRIES.get(rig.session_uid)
    if e is None or e.dirty or e.predictable is None or not e.predictable[1]:
        return False
    ad = rig.animation_data
    if ad is not None and ad.action is not None:
        return False
    last = e.live.last_input(basis=True)
    if last is None or len(rig.pose.bones) != len(e.names):
        return False
    cio.read_bone_matrices(rig, "matrix_basis", e.probe)
    if not np.array_equal(e.probe, last):
        return False
    e.fresh = True  # the channels define the pose and did not move: the verify pass has nothing to find
    return True


def _verify(scene, depsgraph) -> None:
    _schedule_sweep()
    if not _may_write(scene, depsgraph):
        return
    updated = handlers.updated_ids(depsgraph)  # membership of the rigs is all that is asked
    for rig in _scene_rigs(scene):
        try:
            e = ENTRIES.get(rig.session_uid)
            if updated is not None and rig.session_uid not in updated and e is not None and not e.dirty:
                e.fresh = False
                continue  # not evaluated by this update: its pose did not change
            if e is not None and e.fresh and not e.dirty:
                e.fresh = False
                if _constraint_count(rig) == e.constraints:
                    continue  # predicted from channels that alone define the pose (no constraints, NLA
                    # or rotation drivers: _rig_is_predictable): the evaluated pose is the predicted one
                e.predictable = None  # a constraint was added or removed: check the evaluated pose
            got = _entry(rig)
            if got is None:
                continue
            e, _body, key, kb, basis_kb = got
            if not rig.atlas.correctives or rig.atlas.correctives_baked:
                _apply(rig, e, key, kb, basis_kb, None, False)
                continue
            src = rig.evaluated_get(depsgraph) if depsgraph is not None else rig
            cio.read_bone_matrices(src, "matrix", e.buf)
            result = e.live.update_from_host(e.buf, tolerance=_tolerance(e))
            if _apply(rig, e, key, kb, basis_kb, result, e.dirty):
                e.verified_rewrites += 1
                e.predictable = None  # the prediction was wrong (or stale): re-check the rig
                e.modes = None
        except Exception as exc:  # noqa: BLE001 - never raise into Blender
            log_once(
                log,
                f"verify:{rig.name}:{type(exc).__name__}",
                f"ATLAS correctives: evaluation failed for '{rig.name}': {exc}",
                exc_info=True,
            )


# ---------------------------------------------------------------------------------------- handlers
_guarded = handlers.Guard(log, "handler", "ATLAS correctives handler failed")


@persistent
def on_depsgraph_update_pre(scene, depsgraph=None):
    _guarded(_predict, scene, depsgraph, False)


@persistent
def on_depsgraph_update_post(scene, depsgraph=None):
    _guarded(_verify, scene, depsgraph)


@persistent
def on_frame_change_pre(scene, depsgraph=None):
    _guarded(_predict, scene, depsgraph, True)


@persistent
def on_frame_change_post(scene, depsgraph=None):
    _guarded(_verify, scene, depsgraph)


#: (bpy.app.handlers list name, handler), registered by :mod:`atlas_addon.registration` (the caches
#: above are dropped by its reset handler on load, undo and redo)
HANDLERS = (
    ("depsgraph_update_pre", on_depsgraph_update_pre),
    ("depsgraph_update_post", on_depsgraph_update_post),
    ("frame_change_pre", on_frame_change_pre),
    ("frame_change_post", on_frame_change_post),
)


# ---------------------------------------------------------------------------------------- API
def evaluate_now(rig, depsgraph=None) -> np.ndarray | None:
    """Bring one character's corrective key up to date from its evaluated pose (forced write).
    Returns the offsets (V, 3) in use (zeros when switched off), or None without correctives."""
    got = _entry(rig)
    if got is None:
        return None
    e, _body, key, kb, basis_kb = got
    if depsgraph is None:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    e.dirty = True
    src = rig.evaluated_get(depsgraph)
    cio.read_bone_matrices(src, "matrix", e.buf)
    e.live.forget_input()
    e.live.update_from_host(e.buf)
    _apply(rig, e, key, kb, basis_kb, None, True)
    if rig.atlas.correctives and not rig.atlas.correctives_baked:
        return _mapped(e, e.live.delta).copy()
    return np.zeros((e.num_vertices, 3))


def applied_offsets(rig) -> np.ndarray | None:
    """(V, 3) offsets currently stored in the character's active sink (what Blender evaluates)."""
    got = _entry(rig)
    if got is None:
        return None
    e, _body, _key, kb, basis_kb = got
    helper = rig.atlas.corrective_helper if e.helper_name else None
    if helper is not None:
        return sink.read_nodes(helper)
    a = cio.read_key_coordinates(kb)
    b = cio.read_key_coordinates(basis_kb)
    return (a - b).reshape(-1, 3)


def sink_kind(rig) -> str | None:
    got = _entry(rig)
    if got is None:
        return None
    return CorrectiveTarget.NODES if got[0].helper_name else CorrectiveTarget.SHAPE_KEY


def stats(rig) -> dict | None:
    e = ENTRIES.get(rig.session_uid)
    if e is None:
        return None
    return {
        "writes": e.writes,
        "predicted": e.predicted,
        "verified_rewrites": e.verified_rewrites,
        "updates": e.live.updates,
        "skipped": e.live.skipped,
        "groups_recomputed": e.groups_recomputed,
        "memo_hits": e.live.state.memo_hits,
        "sink": CorrectiveTarget.NODES if e.helper_name else CorrectiveTarget.SHAPE_KEY,
    }
