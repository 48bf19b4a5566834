"""The 77-joint ATLAS-style skeleton of the default body: joints, end sites, rest-frame rules,
skeletal attributes (15 scales + 61 lengths), MakeHuman bone folding and pose limits.

All of this is plain data plus small helpers; docs/skeleton.md is generated from the same tables
(``.venv/bin/python tools/report_default_model.py --skeleton-md``) so the documentation cannot drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SIDES = ("l", "r")
FINGERS = ("index", "middle", "ring", "pinky")
FINGER_MH = {"thumb": 1, "index": 2, "middle": 3, "ring": 4, "pinky": 5}
META_CUBE = {"index": "hand-3", "middle": "hand-3", "ring": "hand-2", "pinky": "hand-2"}

# Location sources. ("cube", name) = mean of a MakeHuman joint cube; ("lerp", a, b, t);
# ("subtalar", side) = 0.45 ankle cube + 0.45 COCO heel regressor + 0.10 foot-1 cube.
# z hints: anterior, posterior, up, down, toward_parent_joint (elbow: flexion toward the shoulder),
# palmar (palm normal), mh_roll (Z axis of the MakeHuman bone from its roll, made palmar).


@dataclass(frozen=True)
class JointDef:
    name: str
    parent: str | None
    location: tuple
    target: str  # joint or end site the +Y axis points to
    z_hint: str
    flexion: str  # human-readable meaning of +X rotation
    mh_bones: tuple[str, ...] = ()  # MakeHuman bones folded into this joint's weights
    location_doc: str = ""


@dataclass(frozen=True)
class EndSiteDef:
    name: str
    parent: str
    location: tuple
    doc: str


def _side_joints(s: str) -> list[JointDef]:
    S = s.upper()
    out = [
        JointDef(
            f"clavicle_{s}",
            "spine_04",
            ("cube", f"joint-{s}-clavicle"),
            f"scapula_{s}",
            "anterior",
            "protraction (lateral end forward)",
            (f"clavicle.{S}",),
        ),
        JointDef(
            f"scapula_{s}",
            f"clavicle_{s}",
            ("cube", f"joint-{s}-scapula"),
            f"shoulder_{s}",
            "anterior",
            "protraction",
            (f"shoulder01.{S}",),
        ),
        JointDef(
            f"shoulder_{s}",
            f"scapula_{s}",
            ("cube", f"joint-{s}-shoulder"),
            f"upperarm_twist_{s}",
            "anterior",
            "flexion (arm forward)",
            (f"upperarm01.{S}",),
        ),
        JointDef(
            f"upperarm_twist_{s}",
            f"shoulder_{s}",
            ("lerp", f"joint-{s}-shoulder", f"joint-{s}-elbow", 0.5),
            f"elbow_{s}",
            "anterior",
            "(twist joint: Y = humeral rotation)",
            (f"upperarm02.{S}",),
        ),
        JointDef(
            f"elbow_{s}",
            f"upperarm_twist_{s}",
            ("cube", f"joint-{s}-elbow"),
            f"forearm_twist_{s}",
            "toward_shoulder",
            "flexion",
            (f"lowerarm01.{S}",),
        ),
        JointDef(
            f"forearm_twist_{s}",
            f"elbow_{s}",
            ("lerp", f"joint-{s}-elbow", f"joint-{s}-hand", 0.5),
            f"wrist_{s}",
            "same_as_parent",
            "(twist joint: Y = pronation/supination)",
            (f"lowerarm02.{S}",),
        ),
        JointDef(
            f"wrist_{s}",
            f"forearm_twist_{s}",
            ("cube", f"joint-{s}-hand"),
            f"middle_01_{s}",
            "palmar",
            "palmar flexion",
            (f"wrist.{S}",),
        ),
    ]
    for k in (1, 2, 3):
        parent = f"wrist_{s}" if k == 1 else f"thumb_0{k - 1}_{s}"
        target = f"thumb_0{k + 1}_{s}" if k < 3 else f"thumb_end_{s}"
        out.append(
            JointDef(
                f"thumb_0{k}_{s}",
                parent,
                ("cube", f"joint-{s}-finger-1-{k}"),
                target,
                "mh_roll",
                "flexion (across the palm)",
                (f"finger1-{k}.{S}",),
            )
        )
    for f in FINGERS:
        n = FINGER_MH[f]
        out.append(
            JointDef(
                f"{f}_meta_{s}",
                f"wrist_{s}",
                ("cube", f"joint-{s}-{META_CUBE[f]}"),
                f"{f}_01_{s}",
                "mh_roll",
                "flexion (cupping)",
                (f"metacarpal{n - 1}.{S}",),
            )
        )
        for k in (1, 2, 3):
            parent = f"{f}_meta_{s}" if k == 1 else f"{f}_0{k - 1}_{s}"
            target = f"{f}_0{k + 1}_{s}" if k < 3 else f"{f}_end_{s}"
            out.append(
                JointDef(
                    f"{f}_0{k}_{s}",
                    parent,
                    ("cube", f"joint-{s}-finger-{n}-{k}"),
                    target,
                    "mh_roll",
                    "flexion",
                    (f"finger{n}-{k}.{S}",),
                )
            )
    return out


def _leg_joints(s: str) -> list[JointDef]:
    S = s.upper()
    toes = tuple(f"toe{t}-{k}.{S}" for t in range(1, 6) for k in range(1, 4) if not (t == 1 and k == 3))
    return [
        JointDef(
            f"hip_{s}",
            "pelvis",
            ("cube", f"joint-{s}-upper-leg"),
            f"thigh_twist_{s}",
            "anterior",
            "flexion (thigh forward)",
            (f"upperleg01.{S}",),
        ),
        JointDef(
            f"thigh_twist_{s}",
            f"hip_{s}",
            ("lerp", f"joint-{s}-upper-leg", f"joint-{s}-knee", 0.5),
            f"knee_{s}",
            "anterior",
            "(twist joint: Y = femoral rotation)",
            (f"upperleg02.{S}",),
        ),
        JointDef(
            f"knee_{s}",
            f"thigh_twist_{s}",
            ("cube", f"joint-{s}-knee"),
            f"talocrural_{s}",
            "posterior",
            "flexion (shin backward)",
            (f"lowerleg01.{S}", f"lowerleg02.{S}"),
        ),
        JointDef(
            f"talocrural_{s}",
            f"knee_{s}",
            ("cube", f"joint-{s}-ankle"),
            f"ball_{s}",
            "up",
            "dorsiflexion (toes up)",
            (),
        ),
        JointDef(
            f"subtalar_{s}",
            f"talocrural_{s}",
            ("subtalar", s),
            f"ball_{s}",
            "up",
            "(Y = inversion/eversion)",
            (f"foot.{S}",),
        ),
        JointDef(
            f"ball_{s}",
            f"subtalar_{s}",
            ("cube", f"joint-{s}-foot-1"),
            f"toe_end_{s}",
            "down",
            "toe flexion (toes curl down)",
            toes,
        ),
    ]


def _centre_joints() -> list[JointDef]:
    return [
        JointDef("root", None, ("cube", "joint-ground"), "pelvis", "anterior", "(body orientation)", ("root",)),
        JointDef(
            "pelvis",
            "root",
            ("cube", "joint-pelvis"),
            "spine_01",
            "anterior",
            "anterior pelvic tilt",
            ("spine05", "pelvis.L", "pelvis.R"),
        ),
        JointDef("spine_01", "pelvis", ("cube", "joint-spine-4"), "spine_02", "anterior", "flexion", ("spine04",)),
        JointDef("spine_02", "spine_01", ("cube", "joint-spine-3"), "spine_03", "anterior", "flexion", ("spine03",)),
        JointDef(
            "spine_03",
            "spine_02",
            ("cube", "joint-spine-2"),
            "spine_04",
            "anterior",
            "flexion",
            ("spine02", "breast.L", "breast.R"),
        ),
        JointDef("spine_04", "spine_03", ("cube", "joint-spine-1"), "neck_01", "anterior", "flexion", ("spine01",)),
        JointDef("neck_01", "spine_04", ("cube", "joint-neck"), "neck_02", "anterior", "flexion", ("neck01",)),
        JointDef(
            "neck_02",
            "neck_01",
            ("lerp", "joint-neck", "joint-head", 1 / 3),
            "neck_03",
            "anterior",
            "flexion",
            ("neck02",),
        ),
        JointDef(
            "neck_03",
            "neck_02",
            ("lerp", "joint-neck", "joint-head", 2 / 3),
            "head",
            "anterior",
            "flexion",
            ("neck03",),
        ),
        JointDef("head", "neck_03", ("cube", "joint-head"), "head_end", "anterior", "flexion (nod)", ("head",)),
        JointDef("jaw", "head", ("cube", "joint-mouth"), "jaw_end", "down", "opening", ("jaw",)),
        JointDef("eye_l", "head", ("cube", "joint-l-eye"), "eye_end_l", "down", "look down", ("eye.L",)),
        JointDef("eye_r", "head", ("cube", "joint-r-eye"), "eye_end_r", "down", "look down", ("eye.R",)),
    ]


JOINTS: list[JointDef] = _centre_joints() + _side_joints("l") + _side_joints("r") + _leg_joints("l") + _leg_joints("r")
JOINT_NAMES = [j.name for j in JOINTS]
JOINT_INDEX = {n: i for i, n in enumerate(JOINT_NAMES)}
assert len(JOINTS) == 77, len(JOINTS)

END_SITES: list[EndSiteDef] = [
    EndSiteDef("head_end", "head", ("cube", "joint-head-2"), "top of the head"),
    EndSiteDef("jaw_end", "jaw", ("cube", "joint-jaw"), "chin"),
]
for _s in SIDES:
    END_SITES.append(
        EndSiteDef(f"eye_end_{_s}", f"eye_{_s}", ("cube", f"joint-{_s}-eye-target"), "in front of the eye")
    )
    END_SITES.append(EndSiteDef(f"thumb_end_{_s}", f"thumb_03_{_s}", ("cube", f"joint-{_s}-finger-1-4"), "thumb tip"))
    for _f in FINGERS:
        END_SITES.append(
            EndSiteDef(
                f"{_f}_end_{_s}", f"{_f}_03_{_s}", ("cube", f"joint-{_s}-finger-{FINGER_MH[_f]}-4"), f"{_f} finger tip"
            )
        )
    END_SITES.append(EndSiteDef(f"toe_end_{_s}", f"ball_{_s}", ("cube", f"joint-{_s}-foot-2"), "tip of the big toe"))
END_SITE_NAMES = [e.name for e in END_SITES]
POINT_NAMES = JOINT_NAMES + END_SITE_NAMES  # joints first, then end sites


def mirror_name(name: str) -> str:
    if name.endswith("_l"):
        return name[:-2] + "_r"
    if name.endswith("_r"):
        return name[:-2] + "_l"
    return name


def joint_parents() -> np.ndarray:
    return np.array([-1 if j.parent is None else JOINT_INDEX[j.parent] for j in JOINTS], dtype=np.int32)


def joint_mirror() -> np.ndarray:
    return np.array([JOINT_INDEX[mirror_name(n)] for n in JOINT_NAMES], dtype=np.int32)


# ------------------------------------------------------------------------------------------------
# skeletal attributes
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AttributeDef:
    name: str
    kind: str  # "scale" | "length"
    group: str
    joints: tuple[str, ...]
    doc: str


def _attributes() -> list[AttributeDef]:
    A: list[AttributeDef] = []
    sc = lambda n, g, js, d: A.append(AttributeDef(n, "scale", g, tuple(js), d))  # noqa: E731
    ln = lambda n, g, js, d: A.append(AttributeDef(n, "length", g, tuple(js), d))  # noqa: E731
    # --- 15 scales (log2 units)
    sc("scale_body", "body", ["root"], "whole body size (everything scales about the root on the ground)")
    sc("scale_head", "head", ["head"], "head size (skull, face, eyes, jaw)")
    sc("scale_feet", "feet", ["talocrural_l", "talocrural_r"], "size of both feet (from the ankle down)")
    for s in SIDES:
        sc(f"scale_hand_{s}", "hands", [f"wrist_{s}"], "hand size (palm and fingers)")
    for f in ("thumb", *FINGERS):
        for s in SIDES:
            j = f"thumb_02_{s}" if f == "thumb" else f"{f}_01_{s}"
            sc(f"scale_{f}_{s}", "fingers", [j], f"{f} size from the knuckle out (phalanges and thickness)")
    # --- 61 lengths (fraction of the rest bone)
    ln("length_pelvis_height", "body", ["pelvis"], "pelvis height above the root (legs + hips)")
    for k in range(1, 5):
        ln(f"length_spine_0{k}", "spine", [f"spine_0{k}"], f"spine segment {k} (offset of spine_0{k} from its parent)")
    ln("length_neck_offset", "neck", ["neck_01"], "neck base position on the upper spine")
    ln("length_neck", "neck", ["neck_02", "neck_03", "head"], "neck length (neck_01 to head)")
    for nm, grp, js, doc in (
        ("clavicle", "arms", ["clavicle_{s}"], "sternoclavicular joint position"),
        ("shoulder", "arms", ["scapula_{s}", "shoulder_{s}"], "shoulder width (clavicle to shoulder joint)"),
        ("upperarm", "arms", ["upperarm_twist_{s}", "elbow_{s}"], "upper arm length"),
        ("forearm", "arms", ["forearm_twist_{s}", "wrist_{s}"], "lower arm length"),
        ("hip", "legs", ["hip_{s}"], "hip joint location (pelvis width/height)"),
        ("thigh", "legs", ["thigh_twist_{s}", "knee_{s}"], "upper leg length"),
        ("shin", "legs", ["talocrural_{s}"], "lower leg length"),
        ("foot", "feet", ["ball_{s}"], "foot length (heel to ball)"),
    ):
        for s in SIDES:
            ln(f"length_{nm}_{s}", grp, [j.format(s=s) for j in js], doc)
    for s in SIDES:
        ln(f"length_thumb_base_{s}", "hands", [f"thumb_01_{s}"], "thumb carpometacarpal joint position")
        for f in FINGERS:
            ln(f"length_{f}_base_{s}", "hands", [f"{f}_meta_{s}"], f"{f} carpometacarpal joint position")
    for s in SIDES:
        ln(f"length_thumb_metacarpal_{s}", "fingers", [f"thumb_02_{s}"], "thumb metacarpal")
        ln(f"length_thumb_proximal_{s}", "fingers", [f"thumb_03_{s}"], "thumb proximal phalanx")
        for f in FINGERS:
            ln(f"length_{f}_metacarpal_{s}", "fingers", [f"{f}_01_{s}"], f"{f} metacarpal")
            ln(f"length_{f}_proximal_{s}", "fingers", [f"{f}_02_{s}"], f"{f} proximal phalanx")
            ln(f"length_{f}_intermediate_{s}", "fingers", [f"{f}_03_{s}"], f"{f} intermediate (middle) phalanx")
    return A


ATTRIBUTES = _attributes()
ATTRIBUTE_NAMES = [a.name for a in ATTRIBUTES]
assert len(ATTRIBUTES) == 76 and sum(a.kind == "scale" for a in ATTRIBUTES) == 15, len(ATTRIBUTES)


def attribute_mirror() -> np.ndarray:
    idx = {n: i for i, n in enumerate(ATTRIBUTE_NAMES)}
    return np.array([idx[mirror_name(n)] for n in ATTRIBUTE_NAMES], dtype=np.int32)


def attribute_matrices(num_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(S (J, A) log2-scale weight, T (J, A) length membership) over the 77 joints."""
    J, A = len(JOINTS), len(ATTRIBUTES)
    S = np.zeros((J, A))
    T = np.zeros((J, A))
    for a, att in enumerate(ATTRIBUTES):
        for jn in att.joints:
            (S if att.kind == "scale" else T)[JOINT_INDEX[jn], a] = 1.0
    return S, T


# ------------------------------------------------------------------------------------------------
# MakeHuman bone folding
# ------------------------------------------------------------------------------------------------


def mh_bone_to_joint(rig: dict) -> dict[str, int]:
    """Every MakeHuman bone -> joint index: explicit table, else the nearest mapped ancestor."""
    explicit = {b: JOINT_INDEX[j.name] for j in JOINTS for b in j.mh_bones}
    out: dict[str, int] = {}
    for bone in rig:
        b = bone
        while b not in explicit:
            b = rig[b]["parent"]
            if not b:
                raise KeyError(f"MakeHuman bone {bone} has no mapped ancestor")
        out[bone] = explicit[b]
    return out


# ------------------------------------------------------------------------------------------------
# pose limits (radians, Euler XYZ in the joint frame; left side, right side mirrored)
# ------------------------------------------------------------------------------------------------


def _limits_for(name: str) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    base = name[:-2] if name.endswith(("_l", "_r")) else name
    for f in FINGERS:
        if base.startswith(f + "_"):
            base = "finger" + base[len(f) :]
    table = {
        "root": ((-np.pi, np.pi), (-np.pi / 2, np.pi / 2), (-np.pi, np.pi)),
        "pelvis": ((-np.pi, np.pi), (-np.pi / 2, np.pi / 2), (-np.pi, np.pi)),
        "spine_01": ((-0.25, 0.40), (-0.20, 0.20), (-0.25, 0.25)),
        "spine_02": ((-0.25, 0.40), (-0.20, 0.20), (-0.25, 0.25)),
        "spine_03": ((-0.20, 0.35), (-0.25, 0.25), (-0.20, 0.20)),
        "spine_04": ((-0.20, 0.35), (-0.25, 0.25), (-0.20, 0.20)),
        "neck_01": ((-0.35, 0.30), (-0.35, 0.35), (-0.25, 0.25)),
        "neck_02": ((-0.35, 0.30), (-0.35, 0.35), (-0.25, 0.25)),
        "neck_03": ((-0.35, 0.30), (-0.35, 0.35), (-0.25, 0.25)),
        "head": ((-0.40, 0.35), (-0.45, 0.45), (-0.30, 0.30)),
        "jaw": ((-0.05, 0.45), (-0.05, 0.05), (-0.10, 0.10)),
        "eye": ((-0.40, 0.40), (-0.05, 0.05), (-0.60, 0.60)),
        "clavicle": ((-0.30, 0.30), (-0.20, 0.20), (-0.20, 0.45)),
        "scapula": ((-0.30, 0.30), (-0.20, 0.20), (-0.20, 0.30)),
        "shoulder": ((-0.90, 1.80), (-1.00, 1.00), (-0.80, 1.60)),
        "upperarm_twist": ((-0.05, 0.05), (-0.80, 0.80), (-0.05, 0.05)),
        "elbow": ((0.00, 2.50), (-0.10, 0.10), (-0.10, 0.10)),
        "forearm_twist": ((-0.05, 0.05), (-1.30, 1.30), (-0.05, 0.05)),
        "wrist": ((-1.20, 1.30), (-0.10, 0.10), (-0.40, 0.40)),
        "thumb_01": ((-0.50, 0.80), (-0.40, 0.40), (-0.50, 0.60)),
        "thumb_02": ((-0.20, 1.00), (-0.10, 0.10), (-0.20, 0.20)),
        "thumb_03": ((-0.30, 1.40), (-0.05, 0.05), (-0.05, 0.05)),
        "finger_meta": ((-0.10, 0.30), (-0.05, 0.05), (-0.10, 0.10)),
        "finger_01": ((-0.40, 1.60), (-0.10, 0.10), (-0.35, 0.35)),
        "finger_02": ((-0.05, 1.90), (-0.05, 0.05), (-0.05, 0.05)),
        "finger_03": ((-0.10, 1.40), (-0.05, 0.05), (-0.05, 0.05)),
        "hip": ((-0.50, 2.00), (-0.70, 0.70), (-0.50, 0.80)),
        "thigh_twist": ((-0.05, 0.05), (-0.40, 0.40), (-0.05, 0.05)),
        "knee": ((0.00, 2.40), (-0.30, 0.30), (-0.05, 0.05)),
        "talocrural": ((-0.80, 0.35), (-0.10, 0.10), (-0.10, 0.10)),
        "subtalar": ((-0.05, 0.05), (-0.35, 0.35), (-0.15, 0.15)),
        "ball": ((-1.00, 0.60), (-0.05, 0.05), (-0.10, 0.10)),
    }
    return table[base]


def pose_limits() -> tuple[np.ndarray, np.ndarray]:
    """(min, max) (77, 3). Right-side Y/Z ranges are the negated left ranges (mirror rule (a, -b, -c))."""
    lo = np.zeros((len(JOINTS), 3))
    hi = np.zeros((len(JOINTS), 3))
    for j, name in enumerate(JOINT_NAMES):
        key = name.replace("eye_l", "eye").replace("eye_r", "eye")
        lim = _limits_for(key if key == "eye" else name)
        for c in range(3):
            a, b = lim[c]
            if name.endswith("_r") and c > 0:
                a, b = -b, -a
            lo[j, c], hi[j, c] = a, b
    return lo, hi


# ------------------------------------------------------------------------------------------------
# rest frames
# ------------------------------------------------------------------------------------------------

MIRROR = np.diag([-1.0, 1.0, 1.0])
HINTS = {"anterior": (0.0, -1.0, 0.0), "posterior": (0.0, 1.0, 0.0), "up": (0.0, 0.0, 1.0), "down": (0.0, 0.0, -1.0)}


def blender_bone_matrix(direction: np.ndarray, roll: float) -> np.ndarray:
    """Blender's bone rest matrix (columns X, Y, Z) for a head->tail direction and a roll angle."""
    n = np.asarray(direction, dtype=np.float64)
    n = n / np.linalg.norm(n)
    x, y, z = n
    theta = 1.0 + y
    if theta < 1e-5:
        theta_alt = x * x + z * z
        theta = theta_alt * 0.5 + theta_alt * theta_alt * 0.125
    if theta < 1e-12:
        B = np.diag([-1.0, -1.0, 1.0])
    else:
        B = np.array([[1 - x * x / theta, x, -x * z / theta], [-x, y, -z], [-x * z / theta, z, 1 - z * z / theta]])
    c, s = np.cos(roll), np.sin(roll)
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    R = np.eye(3) + s * K + (1 - c) * (K @ K)
    return R @ B


def palmar_direction(points: np.ndarray, side: str) -> np.ndarray:
    """Unit palm normal pointing out of the palm (the way the fingers curl)."""
    P = {n: points[i] for i, n in enumerate(POINT_NAMES)}
    wr, i1, p1 = P[f"wrist_{side}"], P[f"index_01_{side}"], P[f"pinky_01_{side}"]
    n = np.cross(i1 - wr, p1 - wr)
    n /= np.linalg.norm(n)
    # orient by the rest curl of the middle finger (tip lies on the palmar side of the knuckle axis)
    m1, m2, tip = P[f"middle_01_{side}"], P[f"middle_02_{side}"], P[f"middle_end_{side}"]
    y = (m2 - m1) / np.linalg.norm(m2 - m1)
    curl = (tip - m1) - y * ((tip - m1) @ y)
    if curl @ n < 0:
        n = -n
    return n


def rest_frames(points: np.ndarray, rig: dict) -> np.ndarray:
    """(77, 3, 3) world rest frames (columns X, Y, Z) from the template points (joints + end sites).

    Left and centre joints follow their rule; right joints are the mirror images ``M R_l D``.
    """
    from atlas_addon.core.frames import aligned_frame

    idx = {n: i for i, n in enumerate(POINT_NAMES)}
    frames = np.zeros((len(JOINTS), 3, 3))
    for j, jd in enumerate(JOINTS):
        if jd.name.endswith("_r"):
            continue
        side = "l"
        y = points[idx[jd.target]] - points[j]
        if jd.z_hint in HINTS:
            z = np.array(HINTS[jd.z_hint])
        elif jd.z_hint == "toward_shoulder":
            z = points[idx[f"shoulder_{side}"]] - points[j]
        elif jd.z_hint == "same_as_parent":
            z = frames[JOINT_INDEX[jd.parent]][:, 2]
        elif jd.z_hint == "palmar":
            z = palmar_direction(points, side)
        elif jd.z_hint == "mh_roll":
            z = blender_bone_matrix(y, rig[jd.mh_bones[0]]["roll"])[:, 2]
            if z @ palmar_direction(points, side) < 0:
                z = -z
        else:
            raise ValueError(jd.z_hint)
        frames[j] = aligned_frame(y, z)
    D = np.diag([-1.0, 1.0, 1.0])
    for j, jd in enumerate(JOINTS):
        if jd.name.endswith("_r"):
            frames[j] = MIRROR @ frames[JOINT_INDEX[mirror_name(jd.name)]] @ D
    return frames
