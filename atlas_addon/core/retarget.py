"""Retargeting skeletal motion onto an ATLAS skeleton (numpy only; docs/animation.md).

The Blender layer (``atlas_addon/anim/bvh.py``) reads a BVH file with Blender's bundled importer into
a temporary armature and hands this module plain arrays: per frame and source joint the world-space
rotation *relative to the source's rest pose* and the world position. Everything else happens here,
on matrices and name maps as data:

1. **Name maps** (:class:`JointMap`): ATLAS joint -> accepted source names. Built in: ``atlas`` (the
   model's own names, e.g. a BVH exported from an ATLAS character), ``cmu`` (CMU mocap conversions,
   their ASF names and the Daz/Poser names) and ``mixamo`` (any ``prefix:`` namespace); user maps are
   JSON files (:meth:`JointMap.load`). With no map given the built-in map matching the most joints is
   used.
2. **Axes**: the rotation among the 24 axis-aligned ones that best maps the source's mapped bone
   directions onto the ATLAS template's (BVH files are Y-up facing +Z, Blender's are Z-up facing −Y).
3. **Rest alignment**: a source's rest pose is often a T-pose while ATLAS rests in an A-pose, and
   source bones may point anywhere (+Z, any roll). Rest frames are never compared: for each mapped
   joint the smallest rotation ``A_j`` taking the ATLAS rest direction of its bone (towards its mapped
   child, or its end site) onto the source's rest direction of the same bone is computed once. The
   ATLAS directions are the template's when the source rests exactly like it (a BVH exported from
   any ATLAS character: ``A = I``, rotations are copied exactly across identities), else those of
   the character's own shaped skeleton (limbs then point exactly where the source's do).
4. **Transfer of world-space rotation deltas**: with ``D_s(f) = W_s(f) · W_s(rest)⁻¹`` the world
   rotation of the source joint relative to its rest, the ATLAS joint's world rotation is
   ``W_j(f) = D_s(f) · A_j · R_j(rest)`` and its pose is ``PreRot_jᵀ · W_parent(f)ᵀ · W_j(f)`` as
   Euler XYZ. Raw channels are never copied, so source rest frames and rolls do not matter. Unmapped
   ATLAS joints stay at rest (pose 0); they are reported by name, as are unused source joints.
5. **Root motion**: the topmost mapped ATLAS joint (the motion root, usually the pelvis) follows the
   source joint's world position times ``leg length ATLAS / leg length source`` (hip → knee → ankle
   segment lengths, left/right mean), which also converts units; with ``scale_root=False`` the
   position is only converted to metres (``unit``). The ground is the source's z = 0 plane.
6. **Time**: a frame range of the source and resampling to the scene's rate (slerp of the world
   deltas, lerp of positions); rates that differ by less than 0.1 % count as equal (``Frame Time:
   0.033333`` is 30.0003 fps).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from itertools import permutations, product
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BvhMappingError, JointMapError
from .naming import joint_side, name_tokens
from .params import Params
from .rotation import matrix_to_euler_xyz, quat_xyzw_to_matrix

__all__ = [
    "JOINT_MAP_FORMAT",
    "JointMap",
    "Resolution",
    "RetargetPlan",
    "RetargetResult",
    "SourceSkeleton",
    "axis_rotations",
    "builtin_maps",
    "detect_axes",
    "get_map",
    "matrices_to_quats",
    "plan_retarget",
    "quats_to_matrices",
    "resample",
    "resolve",
    "resolve_auto",
    "retarget",
    "sample_times",
    "unwrap_euler_xyz",
]

JOINT_MAP_FORMAT = "atlas-joint-map"
MAX_MAP_BYTES = 1024 * 1024
TEMPLATE_MATCH = 0.25  # degrees: a source rest this close to the model's template is an ATLAS rest
END_SITE_TOLERANCE = 35.0  # degrees between an End Site and the direction inherited from the parent
SAME_RATE = 1e-3  # relative difference of frame rates treated as equal (6-decimal Frame Time rounding)


# ---------------------------------------------------------------------------------------------- maps
@dataclass(frozen=True)
class JointMap:
    """ATLAS joint name -> accepted source joint names (aliases, first match wins).

    ``identity=True`` maps every ATLAS joint from a source joint of the same name (the built-in
    ``atlas`` map). Entries naming joints a model does not have are skipped for built-in maps and
    reported for user maps.
    """

    name: str
    joints: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    description: str = ""
    identity: bool = False
    builtin: bool = False

    @classmethod
    def from_dict(cls, data: Any, where: str = "<map>") -> JointMap:
        if not isinstance(data, dict):
            raise JointMapError(f"{where}: a joint map is a JSON object")
        fmt = data.get("format", JOINT_MAP_FORMAT)
        if fmt != JOINT_MAP_FORMAT:
            raise JointMapError(f"{where}: format {fmt!r} is not {JOINT_MAP_FORMAT!r}")
        version = data.get("version", 1)
        if version != 1:
            raise JointMapError(f"{where}: version {version!r} is not supported (1)")
        unknown = set(data) - {"format", "version", "name", "description", "joints"}
        if unknown:
            raise JointMapError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        joints = data.get("joints")
        if not isinstance(joints, dict) or not joints:
            raise JointMapError(f"{where}: 'joints' must be a non-empty object {{atlas_joint: source name(s)}}")
        out: dict[str, tuple[str, ...]] = {}
        used: dict[str, str] = {}
        for target, src in joints.items():
            names = [src] if isinstance(src, str) else src
            if not isinstance(names, list) or not names or not all(isinstance(s, str) and s.strip() for s in names):
                raise JointMapError(f"{where}: joints[{target!r}] must be a source joint name or a list of names")
            for s in names:
                if s in used and used[s] != target:
                    raise JointMapError(f"{where}: source joint {s!r} is mapped to both {used[s]!r} and {target!r}")
                used[s] = target
            out[str(target)] = tuple(names)
        name = data.get("name", Path(where).stem if where != "<map>" else "user")
        if not isinstance(name, str):
            raise JointMapError(f"{where}: 'name' must be a string")
        return cls(name=name, joints=out, description=str(data.get("description", "")))

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": JOINT_MAP_FORMAT,
            "version": 1,
            "name": self.name,
            "description": self.description,
            "joints": {t: (s[0] if len(s) == 1 else list(s)) for t, s in self.joints.items()},
        }

    @classmethod
    def load(cls, path: str | Path) -> JointMap:
        p = Path(path)
        if not p.is_file():
            raise JointMapError(f"{p}: no such joint-map file")
        if p.stat().st_size > MAX_MAP_BYTES:
            raise JointMapError(f"{p}: more than {MAX_MAP_BYTES // 1024} kB, not a joint map")
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise JointMapError(f"{p}: not valid JSON ({exc})") from None
        return cls.from_dict(data, str(p))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")

    def for_model(self, target_names: Iterable[str]) -> JointMap:
        """The identity map expanded to a model's joints (other maps unchanged)."""
        if not self.identity:
            return self
        return JointMap(self.name, {n: (n,) for n in target_names}, self.description, False, self.builtin)


def _sided(left: Mapping[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """Add the right side of a left-side table (ATLAS ``_l`` -> ``_r``, source Left/l/L -> Right/r/R)."""
    out = dict(left)
    for target, sources in left.items():
        if not target.endswith("_l"):
            continue
        right = []
        for s in sources:
            if s.startswith("Left"):
                right.append("Right" + s[4:])
            elif s.startswith("L") and s[1:2].isupper():  # LThumb, LHipJoint
                right.append("R" + s[1:])
            elif s.startswith("l"):  # Daz lShldr, ASF lfemur
                right.append("r" + s[1:])
            else:
                right.append(s)
        out[target[:-2] + "_r"] = tuple(right)
    return out


# Targets name joints of the built-in body (docs/skeleton.md) and of the synthetic test model
# (spine, chest, neck, ankle_*); a model uses the entries naming its joints.
_CMU = _sided(
    {
        "pelvis": ("Hips", "root", "hip"),
        "spine_01": ("LowerBack", "lowerback", "abdomen"),
        "spine_02": ("Spine", "upperback"),
        "spine_04": ("Spine1", "thorax", "chest"),
        "neck_01": ("Neck", "lowerneck", "neck"),
        "neck_03": ("Neck1", "upperneck"),
        "head": ("Head", "head"),
        "spine": ("LowerBack", "lowerback", "abdomen"),
        "chest": ("Spine1", "thorax", "chest"),
        "neck": ("Neck", "lowerneck", "neck"),
        "clavicle_l": ("LeftShoulder", "lclavicle", "lCollar"),
        "shoulder_l": ("LeftArm", "lhumerus", "lShldr"),
        "elbow_l": ("LeftForeArm", "lradius", "lForeArm"),
        "wrist_l": ("LeftHand", "lwrist", "lHand"),
        "thumb_01_l": ("LThumb", "lthumb"),
        "hip_l": ("LeftUpLeg", "lfemur", "lThigh"),
        "knee_l": ("LeftLeg", "ltibia", "lShin"),
        "talocrural_l": ("LeftFoot", "lfoot", "lFoot"),
        "ankle_l": ("LeftFoot", "lfoot", "lFoot"),
        "ball_l": ("LeftToeBase", "ltoes"),
    }
)
_MIXAMO_LEFT = {
    "pelvis": ("Hips",),
    "spine_01": ("Spine",),
    "spine_02": ("Spine1",),
    "spine_04": ("Spine2",),
    "neck_01": ("Neck",),
    "head": ("Head",),
    "spine": ("Spine",),
    "chest": ("Spine2",),
    "neck": ("Neck",),
    "clavicle_l": ("LeftShoulder",),
    "shoulder_l": ("LeftArm",),
    "elbow_l": ("LeftForeArm",),
    "wrist_l": ("LeftHand",),
    "hip_l": ("LeftUpLeg",),
    "knee_l": ("LeftLeg",),
    "talocrural_l": ("LeftFoot",),
    "ankle_l": ("LeftFoot",),
    "ball_l": ("LeftToeBase",),
}
for _finger, _atlas in (("Thumb", "thumb"), ("Index", "index"), ("Middle", "middle"), ("Ring", "ring")):
    for _k in (1, 2, 3):
        _MIXAMO_LEFT[f"{_atlas}_0{_k}_l"] = (f"LeftHand{_finger}{_k}",)
for _k in (1, 2, 3):
    _MIXAMO_LEFT[f"pinky_0{_k}_l"] = (f"LeftHandPinky{_k}",)
_MIXAMO = _sided(_MIXAMO_LEFT)

_BUILTIN = {
    "atlas": JointMap("atlas", {}, "the model's own joint names (a BVH exported from an ATLAS character)", True, True),
    "cmu": JointMap(
        "cmu", _CMU, "CMU mocap BVH conversions (Hips, LowerBack, LeftUpLeg, ...), ASF and Daz names", builtin=True
    ),
    "mixamo": JointMap("mixamo", _MIXAMO, "Mixamo rigs (mixamorig:Hips, LeftArm, LeftHandIndex1, ...)", builtin=True),
}


def builtin_maps() -> dict[str, JointMap]:
    return dict(_BUILTIN)


def get_map(spec: str | Path | dict | JointMap | None) -> JointMap | None:
    """A map from a built-in name, a JSON file path, a dict or a JointMap (None = automatic)."""
    if spec is None or isinstance(spec, JointMap):
        return spec
    if isinstance(spec, dict):
        return JointMap.from_dict(spec)
    key = str(spec)
    if key.lower() in _BUILTIN:
        return _BUILTIN[key.lower()]
    if key.lower() in ("", "auto"):
        return None
    if not key.lower().endswith(".json") and not Path(key).is_file():
        raise JointMapError(f"unknown joint map {key!r} (built in: {', '.join(_BUILTIN)}; or a .json file)")
    return JointMap.load(key)


def _normal(name: str) -> str:
    """Name without a namespace prefix (``mixamorig:``, ``Armature|``), case-folded."""
    for sep in (":", "|"):
        if sep in name:
            name = name.rsplit(sep, 1)[1]
    return name.casefold()


@dataclass
class Resolution:
    """A map applied to one source and one model."""

    map_name: str
    pairs: list[tuple[int, int]]  # (target joint, source joint), target order
    source_names: list[str]
    target_names: list[str]
    missing_targets: list[str] = field(default_factory=list)  # user-map entries for joints the model lacks

    @property
    def source_of(self) -> np.ndarray:
        out = np.full(len(self.target_names), -1, dtype=np.int64)
        for t, s in self.pairs:
            out[t] = s
        return out

    @property
    def unmapped_target(self) -> list[str]:
        used = {t for t, _ in self.pairs}
        return [n for i, n in enumerate(self.target_names) if i not in used]

    @property
    def unmapped_source(self) -> list[str]:
        used = {s for _, s in self.pairs}
        return [n for i, n in enumerate(self.source_names) if i not in used]

    def mapping(self) -> dict[str, str]:
        return {self.target_names[t]: self.source_names[s] for t, s in self.pairs}


def resolve(jmap: JointMap, source_names: list[str], target_names: list[str]) -> Resolution:
    """Match a map's entries against a source's joint names (exact first, then without namespace
    prefix and case-insensitively when that is unambiguous)."""
    jmap = jmap.for_model(target_names)
    exact = {n: i for i, n in enumerate(source_names)}
    normal: dict[str, list[int]] = {}
    for i, n in enumerate(source_names):
        normal.setdefault(_normal(n), []).append(i)
    tindex = {n: i for i, n in enumerate(target_names)}
    pairs: list[tuple[int, int]] = []
    used: dict[int, str] = {}
    missing = []
    for target, aliases in jmap.joints.items():
        if target not in tindex:
            missing.append(target)
            continue
        hit = None
        for a in aliases:
            if a in exact:
                hit = exact[a]
                break
        if hit is None:
            for a in aliases:
                cands = normal.get(_normal(a), [])
                if len(cands) == 1:
                    hit = cands[0]
                    break
        if hit is None:
            continue
        if hit in used:
            raise JointMapError(
                f"map '{jmap.name}': source joint {source_names[hit]!r} matches both {used[hit]!r} and {target!r}"
            )
        used[hit] = target
        pairs.append((tindex[target], hit))
    pairs.sort()
    return Resolution(jmap.name, pairs, list(source_names), list(target_names), [] if jmap.builtin else missing)


def resolve_auto(source_names: list[str], target_names: list[str], jmap: JointMap | None = None) -> Resolution:
    """Resolve ``jmap`` or, if None, the built-in map matching the most joints. Raises
    :class:`BvhMappingError` listing the source names when nothing usable matches."""
    if jmap is not None:
        res = resolve(jmap, source_names, target_names)
    else:
        tries = [resolve(m, source_names, target_names) for m in _BUILTIN.values()]
        res = max(tries, key=lambda r: len(r.pairs))  # first best wins: atlas, cmu, mixamo
    if len(res.pairs) < 2:
        which = f"map '{res.map_name}'" if jmap is not None else f"any built-in map ({', '.join(_BUILTIN)})"
        unknown = res.unmapped_source
        shown = ", ".join(unknown[:40]) + (" ..." if len(unknown) > 40 else "")
        raise BvhMappingError(
            f"the BVH joints do not match {which}: {len(res.pairs)} of {len(source_names)} joints mapped. "
            f"Unknown joint names: {shown}. Pass a JSON joint map (docs/animation.md)",
            unknown,
        )
    return res


# --------------------------------------------------------------------------------------- skeletons
@dataclass
class SourceSkeleton:
    """A source skeleton in its rest pose: file units and axes (BVH joints have no rest rotation)."""

    names: list[str]
    parents: np.ndarray  # (Js,) -1 for roots, parents first
    rest_positions: np.ndarray  # (Js, 3)
    end_sites: list[np.ndarray | None]  # rest position of each joint's End Site (or None)

    @classmethod
    def from_bvh(cls, bvh) -> SourceSkeleton:
        return cls(
            bvh.names, bvh.parents, bvh.rest_positions, [bvh.end_site_position(i) for i in range(len(bvh.joints))]
        )

    def is_descendant(self, j: int, ancestor: int) -> bool:
        while j >= 0:
            if j == ancestor:
                return True
            j = int(self.parents[j])
        return False


def axis_rotations() -> np.ndarray:
    """The 24 proper rotations that permute and flip the coordinate axes, (24, 3, 3)."""
    out = []
    for perm in permutations(range(3)):
        for signs in product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            for r, (c, s) in enumerate(zip(perm, signs)):
                m[r, c] = s
            if np.linalg.det(m) > 0:
                out.append(m)
    return np.array(out)


Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # BVH convention: Y up, faces +Z
Z_UP = np.eye(3)  # Blender convention: Z up, faces -Y (BVH files written by Blender)


def _bone_pairs(res: Resolution, target_parents: np.ndarray, source: SourceSkeleton) -> list[tuple[int, int, int, int]]:
    """(target joint, its nearest mapped target ancestor, their sources) for consistent bones."""
    src = res.source_of
    out = []
    for t, s in res.pairs:
        a = int(target_parents[t])
        while a >= 0 and src[a] < 0:
            a = int(target_parents[a])
        if a >= 0 and source.is_descendant(s, int(src[a])) and s != src[a]:
            out.append((t, a, s, int(src[a])))
    return out


def detect_axes(
    source: SourceSkeleton, res: Resolution, target_parents: np.ndarray, target_rest: np.ndarray
) -> np.ndarray:
    """The axis-aligned rotation (3, 3) that best maps source bone directions onto the target's.

    Scores every one of the 24 candidates by the length-weighted agreement of all mapped bones;
    T-pose arms against A-pose arms cost little next to the spine and legs that agree exactly.
    """
    bones = _bone_pairs(res, target_parents, source)
    if not bones:
        return Z_UP.copy()
    ds = np.array([source.rest_positions[s] - source.rest_positions[sa] for _, _, s, sa in bones])
    dt = np.array([target_rest[t] - target_rest[a] for t, a, _, _ in bones])
    ns = np.linalg.norm(ds, axis=1)
    nt = np.linalg.norm(dt, axis=1)
    ok = (ns > 1e-9) & (nt > 1e-9)
    if not ok.any():
        return Z_UP.copy()
    us = ds[ok] / ns[ok, None]
    ut = dt[ok] / nt[ok, None]
    w = nt[ok]
    cands = axis_rotations()
    scores = np.einsum("n,kni,ni->k", w, np.einsum("kij,nj->kni", cands, us), ut)
    return cands[int(np.argmax(scores))]


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors in degrees (0 for a zero vector)."""
    n = float(np.linalg.norm(a) * np.linalg.norm(b))
    if n < 1e-12:
        return 0.0
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / n))))


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction a onto direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


_HIP = ("hip", "thigh", "upleg", "upperleg", "femur")
_KNEE = ("knee", "shin", "lowleg", "lowerleg", "calf", "tibia")
_ANKLE = ("ankle", "talocrural", "foot")


def _find(names: list[str], words: tuple[str, ...], side: str) -> int:
    for j, n in enumerate(names):
        t = set(name_tokens(n))
        if joint_side(n) == side and t & set(words) and "twist" not in t:
            return j
    return -1


def leg_joints(names: list[str]) -> list[tuple[int, int, int]]:
    """(hip, knee, ankle) joint indices per side found by name (sides whose chain is incomplete are skipped)."""
    out = []
    for side in ("L", "R"):
        chain = (_find(names, _HIP, side), _find(names, _KNEE, side), _find(names, _ANKLE, side))
        if min(chain) >= 0:
            out.append(chain)
    return out


def _chain_length(pos: np.ndarray, chain: tuple[int, int, int]) -> float:
    h, k, a = chain
    return float(np.linalg.norm(pos[k] - pos[h]) + np.linalg.norm(pos[a] - pos[k]))


def auto_unit(size: float) -> float:
    """Metres per source unit: the power of ten that puts a leg-sized length into [0.3, 3) m."""
    if not size > 0:
        return 1.0
    return 10.0 ** -math.floor(math.log10(size / 0.3))


@dataclass
class RetargetPlan:
    """Everything needed to turn source frames into ATLAS poses (computed once per import)."""

    resolution: Resolution
    parents: np.ndarray  # target (J,)
    prerotations: np.ndarray  # (J, 3, 3)
    rest_rotations: np.ndarray  # (J, 3, 3) template rest world rotations (identity-independent)
    source_of: np.ndarray  # (J,) source joint or -1
    alignment: np.ndarray  # (J, 3, 3) A_j, target axes
    aim: list[str]  # per target joint: what its rest direction was taken from ("" unmapped)
    axes: np.ndarray  # (3, 3) source axes -> target axes
    root: int  # motion root (target joint) or -1
    root_source: int
    root_rest: np.ndarray  # (3,) rest position of the motion root with the character's identity (m)
    position_scale: float  # metres per source unit applied to root positions
    unit: float  # metres per source unit
    leg_ratio: float | None  # target leg / source leg (m per source unit) or None
    rest_reference: str  # "template" (the source rests like the model's template) or "identity"
    source_leg: float | None
    target_leg: float | None
    notes: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        return {
            "map": self.resolution.map_name,
            "mapped": self.resolution.mapping(),
            "unmapped_atlas_joints": self.resolution.unmapped_target,
            "unused_source_joints": self.resolution.unmapped_source,
            "axes": self.axes.astype(int).tolist(),
            "rest_reference": self.rest_reference,
            "motion_root": self.resolution.target_names[self.root] if self.root >= 0 else None,
            "unit_m": self.unit,
            "leg_ratio": self.leg_ratio,
            "source_leg": self.source_leg,
            "target_leg_m": self.target_leg,
            "position_scale": self.position_scale,
            "notes": list(self.notes),
        }


def plan_retarget(
    model,
    params: Params | None,
    source: SourceSkeleton,
    res: Resolution,
    scale_root: bool = True,
    unit: float | None = None,
    axes: str | np.ndarray = "AUTO",
    first_frame_positions: np.ndarray | None = None,
) -> RetargetPlan:
    """Plan the retargeting of ``source`` onto ``model`` with the identity of ``params``.

    axes : "AUTO", "Y" (Y up, facing +Z: the BVH convention), "Z" (Z up, facing −Y: Blender) or a (3, 3)
    unit : metres per source unit (None = automatic from the source's leg length)
    first_frame_positions : (Js, 3) posed source positions of the first frame (segment lengths when
        position channels override the OFFSETs, as in Mixamo files and Blender exports)
    """
    parents = np.asarray(model.joint_parents, dtype=np.int64)
    J = parents.size
    tnames = list(model.joint_names)
    template = np.asarray(model.rest.translations)
    if isinstance(axes, str):
        key = axes.upper()
        if key == "AUTO":
            M = detect_axes(source, res, parents, template)
        elif key == "Y":
            M = Y_UP.copy()
        elif key == "Z":
            M = Z_UP.copy()
        else:
            raise ValueError(f"axes must be 'AUTO', 'Y', 'Z' or a 3x3 rotation, not {axes!r}")
    else:
        M = np.asarray(axes, dtype=np.float64).reshape(3, 3)
    src_rest = source.rest_positions @ M.T
    src_of = res.source_of
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[int(p)].append(j)
    site_of: list[list[int]] = [[] for _ in range(J)]
    for s, p in enumerate(np.asarray(model.end_site_parents, dtype=np.int64)):
        site_of[int(p)].append(s)
    rest_rot = np.asarray(model.rest.rotations)
    p_full = (params or Params()).resolved(model)
    ident_m = model.rest_joint_matrices_for(p_full)
    ident = ident_m[:, :3, 3]
    notes: list[str] = []
    # 1. the direction of every mapped joint: its first mapped joint below, most along its bone (+Y)
    aim_child = np.full(J, -1, dtype=np.int64)
    for j in range(J):
        if src_of[j] < 0:
            continue
        s = int(src_of[j])
        yaxis = rest_rot[j][:, 1]
        best_cos = -2.0
        stack = list(children[j])
        while stack:
            c = stack.pop()
            if src_of[c] >= 0:
                sc = int(src_of[c])
                d = template[c] - template[j]
                n = float(np.linalg.norm(d))
                if n > 1e-9 and sc != s and source.is_descendant(sc, s):
                    cos = float(d @ yaxis) / n
                    if cos > best_cos:
                        aim_child[j], best_cos = c, cos
                continue
            stack.extend(children[c])
    # 2. compare like with like: a source whose rest is the model's template (a BVH exported from any
    # ATLAS character) is aligned with the template, so joint rotations are copied exactly whatever
    # the two identities; any other source with the character's own rest skeleton, so its limbs point
    # exactly where the source's do (identities change some bone directions by ~1°).
    devs = [
        _angle(template[k] - template[j], src_rest[int(src_of[k])] - src_rest[int(src_of[j])])
        for j, k in enumerate(aim_child)
        if k >= 0
    ]
    use_template = bool(devs) and max(devs) < TEMPLATE_MATCH
    ref_pos = template if use_template else ident
    ref_frame = rest_rot if use_template else ident_m[:, :3, :3]  # (identity: includes the joint scale)
    # 3. rest alignment per joint (parents first)
    align = np.broadcast_to(np.eye(3), (J, 3, 3)).copy()
    aim = [""] * J
    for j in range(J):
        p = int(parents[j])
        if src_of[j] < 0:
            align[j] = align[p] if p >= 0 else np.eye(3)
            continue
        s = int(src_of[j])
        q = p  # nearest mapped ancestor: its alignment is inherited when j has no direction of its own
        while q >= 0 and src_of[q] < 0:
            q = int(parents[q])
        inherited = align[q] if q >= 0 else np.eye(3)
        dt = ds = None
        best = int(aim_child[j])
        if best >= 0:
            dt = ref_pos[best] - ref_pos[j]
            ds = src_rest[int(src_of[best])] - src_rest[s]
            aim[j] = tnames[best]
        elif site_of[j] and (end_site := source.end_sites[s]) is not None:
            offs = np.asarray(model.end_site_offsets)[site_of[j]]
            k = int(np.argmax(offs[:, 1] / np.maximum(np.linalg.norm(offs, axis=1), 1e-12)))
            site_dt = ref_frame[j] @ offs[k]
            site_ds = end_site @ M.T - src_rest[s]
            # An End Site is anatomy in mocap files (head top, toe tip) but only a bone tail in files
            # exported from rigs whose bones point anywhere (+Z, any roll): use it only where it agrees
            # with the inherited alignment (within END_SITE_TOLERANCE), else inherit.
            pred = inherited @ site_dt
            n = float(np.linalg.norm(pred) * np.linalg.norm(site_ds))
            if n > 1e-12 and float(pred @ site_ds) / n > math.cos(math.radians(END_SITE_TOLERANCE)):
                dt, ds = site_dt, site_ds
                aim[j] = f"end site {model.end_site_names[site_of[j][k]]}"
            else:
                notes.append(f"the End Site of {source.names[s]!r} does not follow the limb: ignored")
        if dt is not None and ds is not None and np.linalg.norm(dt) > 1e-9 and np.linalg.norm(ds) > 1e-9:
            align[j] = _swing(dt, ds)
        else:
            align[j] = inherited
            aim[j] = f"as {tnames[q]}" if q >= 0 else "none"
    # motion root: the mapped joint all other mapped joints descend from
    mapped = [t for t, _ in res.pairs]
    depth = np.zeros(J, dtype=np.int64)
    for j in range(J):
        depth[j] = 0 if parents[j] < 0 else depth[parents[j]] + 1
    root = min(mapped, key=lambda t: (depth[t], t))

    def descends(j: int, a: int) -> bool:
        while j >= 0:
            if j == a:
                return True
            j = int(parents[j])
        return False

    if not all(descends(t, root) for t in mapped):
        notes.append("the mapped joints have no common mapped root: no root motion")
        root = -1
    root_source = int(src_of[root]) if root >= 0 else -1
    root_rest = ident[root].copy() if root >= 0 else np.zeros(3)
    # leg lengths: the target's with its identity, the source's from the same joints
    source_pos = src_rest if first_frame_positions is None else np.asarray(first_frame_positions) @ M.T
    tl, sl = [], []
    for chain in leg_joints(tnames):
        if all(src_of[c] >= 0 for c in chain):
            tl.append(_chain_length(ident, chain))
            sl.append(_chain_length(source_pos, tuple(int(src_of[c]) for c in chain)))  # type: ignore[arg-type]
    source_leg = float(np.mean(sl)) if sl else None
    target_leg = float(np.mean(tl)) if tl else None
    leg_ratio = target_leg / source_leg if source_leg and target_leg else None
    if unit is None:
        if source_leg:
            size = source_leg
        else:
            ext = src_rest.max(axis=0) - src_rest.min(axis=0)
            size = 0.5 * float(ext.max())
        unit = auto_unit(size)
    if scale_root and leg_ratio is None and root >= 0:
        notes.append("no hip-knee-ankle chain is mapped: root motion is converted to metres but not scaled")
    scale = leg_ratio if (scale_root and leg_ratio is not None) else unit
    return RetargetPlan(
        resolution=res,
        parents=parents,
        prerotations=np.asarray(model.prerotation_matrices),
        rest_rotations=rest_rot,
        source_of=src_of,
        alignment=align,
        aim=aim,
        axes=M,
        root=root,
        root_source=root_source,
        root_rest=root_rest,
        position_scale=float(scale),
        unit=float(unit),
        leg_ratio=leg_ratio,
        rest_reference="template" if use_template else "identity",
        source_leg=source_leg,
        target_leg=target_leg,
        notes=notes,
    )


@dataclass
class RetargetResult:
    pose: np.ndarray  # (F, J, 3) Euler XYZ, continuous over frames
    root_offset: np.ndarray  # (F, 3) armature-space translation of the whole character (m)
    root_position: np.ndarray  # (F, 3) where the motion root is placed (armature space, m)
    world_rotations: np.ndarray  # (F, J, 3, 3) armature-space joint rotations the pose produces


def retarget(plan: RetargetPlan, rotations: np.ndarray, positions: np.ndarray) -> RetargetResult:
    """Source world rotation deltas (F, Js, 3, 3) and positions (F, Js, 3), file axes and units ->
    ATLAS poses and root offsets (see the module docstring)."""
    rot = np.asarray(rotations, dtype=np.float64)
    pos = np.asarray(positions, dtype=np.float64)
    F = rot.shape[0]
    J = plan.parents.size
    M = plan.axes
    W = np.zeros((F, J, 3, 3))
    pose = np.zeros((F, J, 3))
    for j in range(J):
        p = int(plan.parents[j])
        s = int(plan.source_of[j])
        if s < 0:
            W[:, j] = (W[:, p] if p >= 0 else np.eye(3)) @ plan.prerotations[j]
            continue
        D = M @ rot[:, s] @ M.T
        W[:, j] = D @ (plan.alignment[j] @ plan.rest_rotations[j])
        parent_w = W[:, p] if p >= 0 else np.broadcast_to(np.eye(3), (F, 3, 3))
        local = plan.prerotations[j].T @ np.swapaxes(parent_w, -1, -2) @ W[:, j]
        pose[:, j] = matrix_to_euler_xyz(local)
    pose = unwrap_euler_xyz(pose)
    if plan.root >= 0:
        target = plan.position_scale * (pos[:, plan.root_source] @ M.T)
        offset = target - plan.root_rest
    else:
        target = np.broadcast_to(plan.root_rest, (F, 3)).copy()
        offset = np.zeros((F, 3))
    return RetargetResult(pose, offset, target, W)


# --------------------------------------------------------------------------------------------- time
def sample_times(
    num_frames: int,
    source_fps: float,
    target_fps: float,
    first: int = 0,
    last: int | None = None,
    resample_rate: bool = True,
) -> np.ndarray:
    """Fractional source frame indices (0-based) sampled at each target frame.

    ``resample_rate=False`` (or rates within 0.1 %) takes one source frame per target frame.
    """
    last = num_frames - 1 if last is None else last
    if not 0 <= first <= last < num_frames:
        raise ValueError(f"frame range {first + 1}..{last + 1} is outside the source's 1..{num_frames}")
    ratio = source_fps / target_fps
    if not resample_rate or abs(ratio - 1.0) < SAME_RATE:
        return np.arange(first, last + 1, dtype=np.float64)
    n = math.floor((last - first) / ratio + 1e-9) + 1
    return first + ratio * np.arange(n, dtype=np.float64)


def matrices_to_quats(m: np.ndarray) -> np.ndarray:
    """Vectorised rotation matrices (..., 3, 3) -> unit quaternions (..., 4) as (x, y, z, w)."""
    m = np.asarray(m, dtype=np.float64)
    t = np.stack(
        [
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
        ],
        axis=-1,
    )
    k = np.argmax(t, axis=-1)
    q = np.empty((*m.shape[:-2], 4))
    x = np.stack(
        [t[..., 0], m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] - m[..., 1, 2]], axis=-1
    )
    y = np.stack(
        [m[..., 0, 1] + m[..., 1, 0], t[..., 1], m[..., 1, 2] + m[..., 2, 1], m[..., 0, 2] - m[..., 2, 0]], axis=-1
    )
    z = np.stack(
        [m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1], t[..., 2], m[..., 1, 0] - m[..., 0, 1]], axis=-1
    )
    w = np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1], t[..., 3]], axis=-1
    )
    for idx, cand in enumerate((x, y, z, w)):
        sel = k == idx
        q[sel] = cand[sel]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def quats_to_matrices(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (x, y, z, w) -> rotation matrices (..., 3, 3)."""
    return quat_xyzw_to_matrix(q)


def resample(rotations: np.ndarray, positions: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (F, J, 3, 3) and positions (F, J, 3) at fractional frame indices (slerp / lerp)."""
    times = np.asarray(times, dtype=np.float64)
    F = rotations.shape[0]
    i0 = np.clip(np.floor(times).astype(np.int64), 0, F - 1)
    i1 = np.clip(i0 + 1, 0, F - 1)
    w = (times - i0)[:, None]
    if np.all(w == 0):
        return rotations[i0].copy(), positions[i0].copy()
    q0 = matrices_to_quats(rotations[i0])
    q1 = matrices_to_quats(rotations[i1])
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-6
    wa = np.where(small, 1 - w[..., None], np.sin((1 - w[..., None]) * theta) / np.where(small, 1, sin))
    wb = np.where(small, w[..., None], np.sin(w[..., None] * theta) / np.where(small, 1, sin))
    q = wa * q0 + wb * q1
    pos = (1 - w[..., None]) * positions[i0] + w[..., None] * positions[i1]
    return quats_to_matrices(q), pos


def unwrap_euler_xyz(euler: np.ndarray) -> np.ndarray:
    """Make Euler XYZ angles (F, ..., 3) continuous over frames (axis 0): each frame takes, of the
    two equivalent triples (x, y, z) and (x + π, π − y, z + π) and their 2π shifts, the one closest
    to the previous frame, so linear keyframe interpolation never spins through a wrap."""
    e = np.array(euler, dtype=np.float64, copy=True)
    two_pi = 2 * np.pi
    for f in range(1, e.shape[0]):
        prev = e[f - 1]
        a = e[f]
        b = np.stack([a[..., 0] + np.pi, np.pi - a[..., 1], a[..., 2] + np.pi], axis=-1)
        ca = prev + (a - prev + np.pi) % two_pi - np.pi  # nearest 2π shift per angle
        cb = prev + (b - prev + np.pi) % two_pi - np.pi
        pick = np.sum((cb - prev) ** 2, axis=-1) < np.sum((ca - prev) ** 2, axis=-1)
        e[f] = np.where(pick[..., None], cb, ca)
    return e
