"""Poses: recovering ATLAS local pose rotations from posed joint matrices, and the pose presets.

**Recovery.** A rig (Blender armature, a retargeted skeleton, …) gives posed joint matrices in its own space.
With rest matrices ``B`` and posed matrices ``P`` (both (J, 4, 4), same space, similarity
transforms), the local pose of joint j with parent p is

    L_j = (B_p⁻¹ B_j)⁻¹ (P_p⁻¹ P_j) = T(loc) · R(θ_j) · s_j

so ``R(θ_j)`` is the rotation part of ``L_j`` with its uniform scale removed. This includes the
effect of constraints/IK (unlike a bone's own rotation channels) and works for any rotation mode.

**Presets** (:func:`pose_preset`: REST, A-pose, T-pose, a demo stance) are computed on the shaped
skeleton by aiming the arm chains (:func:`arm_chains`, found by joint name) along target directions,
so they stay exact for any body the parameters describe.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinds import PosePreset
from .naming import joint_side, name_tokens
from .params import Params
from .rotation import matrix_to_euler_xyz

__all__ = [
    "POSE_PRESETS",
    "ArmChain",
    "arm_chains",
    "local_pose_matrices",
    "local_rotations",
    "pose_preset",
    "relative_rest",
]


def _inv_sim(m: np.ndarray) -> np.ndarray:
    """Inverse of similarity matrices (..., 4, 4) ``[sR | t]``."""
    a = m[..., :3, :3]
    s2 = np.einsum("...ij,...ij->...", a, a) / 3.0  # s^2 (uniform scale)
    inv = np.zeros_like(m)
    at = np.swapaxes(a, -1, -2) / s2[..., None, None]
    inv[..., :3, :3] = at
    inv[..., :3, 3] = -np.einsum("...ij,...j->...i", at, m[..., :3, 3])
    inv[..., 3, 3] = 1.0
    return inv


def relative_rest(rest: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``B_p⁻¹ B_j`` for every joint (roots: ``B_j``). Precompute once per rig."""
    rest = np.asarray(rest, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    out = rest.copy()
    has = parents >= 0
    out[has] = _inv_sim(rest[parents[has]]) @ rest[has]
    return out


def local_pose_matrices(posed: np.ndarray, rest_relative_inv: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """``L_j`` (J, 4, 4) from posed matrices and the inverse of :func:`relative_rest`."""
    posed = np.asarray(posed, dtype=np.float64)
    parents = np.asarray(parents, dtype=np.int64)
    rel = posed.copy()
    has = parents >= 0
    rel[has] = _inv_sim(posed[parents[has]]) @ posed[has]
    return rest_relative_inv @ rel


def local_rotations(
    posed: np.ndarray, rest: np.ndarray | None, parents: np.ndarray, rest_relative_inv: np.ndarray | None = None
) -> np.ndarray:
    """Local pose rotations ``R(θ_j)`` (J, 3, 3) from posed and rest joint matrices (``rest`` may be
    None when the precomputed ``rest_relative_inv`` is given)."""
    if rest_relative_inv is None:
        if rest is None:
            raise ValueError("local_rotations needs the rest matrices or their precomputed relative inverse")
        rest_relative_inv = _inv_sim(relative_rest(rest, parents))
    lm = local_pose_matrices(posed, rest_relative_inv, parents)[..., :3, :3]
    scale = np.cbrt(np.linalg.det(lm))
    return lm / scale[..., None, None]


# ----------------------------------------------------------------------------------------------
# arm chains and pose presets
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArmChain:
    """Joints of one arm: upper (shoulder), lower (elbow), hand (wrist); ``hand_tip`` is the point
    index (joint index, or J + end-site index) that gives the hand's direction (-1 if none)."""

    side: str
    upper: int
    lower: int
    hand: int
    hand_tip: int


_UPPER = ("shoulder", "upperarm", "uparm", "humerus")
_LOWER = ("elbow", "forearm", "lowarm", "lowerarm")
_HAND = ("wrist", "hand")


def _first(model, words: tuple[str, ...], side: str, exclude: tuple[str, ...] = ()) -> int:
    for j, n in enumerate(model.joint_names):
        t = set(name_tokens(n))
        if joint_side(n) == side and t & set(words) and not t & set(exclude):
            return j
    return -1


def _is_descendant(parents: np.ndarray, j: int, ancestor: int) -> bool:
    while j >= 0:
        if j == ancestor:
            return True
        j = int(parents[j])
    return False


def arm_chains(model) -> list[ArmChain]:
    """The left and right arm chains found by name (empty if the model's names are not recognised)."""
    out = []
    parents = model.joint_parents
    for side in ("L", "R"):
        up = _first(model, _UPPER, side, ("twist",))
        lo = _first(model, _LOWER, side, ("twist",))
        ha = _first(model, _HAND, side, ("twist",))
        if min(up, lo, ha) < 0 or not (_is_descendant(parents, lo, up) and _is_descendant(parents, ha, lo)):
            continue
        tip = -1
        for s, p in enumerate(model.end_site_parents):  # an end site of the hand itself
            if int(p) == ha:
                tip = model.num_joints + s
        if tip < 0:  # else the middle finger's first joint, else the hand's first child
            kids = [c for c in range(model.num_joints) if int(parents[c]) == ha]
            mid = [c for c in kids if "middle" in name_tokens(model.joint_names[c])]
            if mid or kids:
                tip = (mid or kids)[0]
        out.append(ArmChain(side, up, lo, ha, tip))
    return out


def _point(model, state, index: int) -> np.ndarray:
    J = model.num_joints
    if index < J:
        return state.translations[index]
    s = index - J
    p = int(model.end_site_parents[s])
    return state.translations[p] + state.scales[p] * state.rotations[p] @ model.end_site_offsets[s]


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a onto unit vector b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:  # opposite: rotate by pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def _aim(model, params: Params, joint: int, target_point: int, direction: np.ndarray) -> None:
    """Set ``params.pose[joint]`` so that the segment joint -> target point points along ``direction``."""
    p = params.copy()
    p.pose[joint] = 0.0
    state = model.skeleton(p)
    d = _point(model, state, target_point) - state.translations[joint]
    if np.linalg.norm(d) < 1e-9:
        return
    frame = state.rotations[joint]  # world rotation of the joint with its own rotation zeroed
    q = _swing(frame.T @ d, frame.T @ np.asarray(direction, dtype=np.float64))
    params.pose[joint] = matrix_to_euler_xyz(q)


POSE_PRESETS = tuple(PosePreset)


def pose_preset(model, params: Params | None, kind: PosePreset | str) -> np.ndarray:
    """Pose (J, 3) for a preset on the skeleton shaped by ``params`` (only skeleton latents and
    attributes matter; the current pose and global transform are ignored).

    * ``REST``: all zero, the model's template pose.
    * ``T_POSE``: upper arm, forearm and hand of both arms straight and horizontal, pointing sideways.
    * ``A_POSE``: the same, 45° below horizontal.
    * ``DEMO``: a relaxed stance for previews (A-pose-like arms with bent elbows, weight on one leg,
      head turned), built from the joints it can find by name.
    """
    try:
        preset = PosePreset(str(kind).upper())
    except ValueError:
        raise ValueError(f"unknown pose preset {kind!r} (expected one of {', '.join(POSE_PRESETS)})") from None
    p = (params or Params()).resolved(model)
    p.pose[:] = 0.0
    p.global_rotation[:] = 0.0
    p.global_translation[:] = 0.0
    if preset == PosePreset.REST:
        return p.pose
    rest_state = model.skeleton(p)
    down = {PosePreset.T_POSE: 0.0, PosePreset.A_POSE: 45.0, PosePreset.DEMO: 62.0}[preset]
    for chain in arm_chains(model):
        sign = 1.0 if rest_state.translations[chain.hand, 0] >= rest_state.translations[chain.upper, 0] else -1.0
        a = np.radians(down)
        u = np.array([sign * np.cos(a), 0.0, -np.sin(a)])
        _aim(model, p, chain.upper, chain.lower, u)
        if preset == PosePreset.DEMO:  # forearms forward, the left one more (a relaxed, asymmetric stance)
            fwd = 1.0 if chain.side == "L" else 0.45
            u2 = np.array([sign * np.cos(a) * 0.7, -fwd, -np.sin(a) * 0.9])
            _aim(model, p, chain.lower, chain.hand, u2 / np.linalg.norm(u2))
        else:
            _aim(model, p, chain.lower, chain.hand, u)
            if chain.hand_tip >= 0:
                _aim(model, p, chain.hand, chain.hand_tip, u)
    if preset == PosePreset.DEMO:
        _demo_extras(model, p)
    return p.pose


def _demo_extras(model, p: Params) -> None:
    names = model.joint_names

    def find(words: tuple[str, ...], side: str, exclude: tuple[str, ...] = ("twist",)) -> int:
        return _first(model, words, side, exclude)

    # frames convention (docs/skeleton.md): +X rotation = flexion for hinges; Y = along the bone
    for side, hip_flex, knee_flex in (("L", 0.30, 0.55), ("R", -0.05, 0.08)):
        hip = find(("hip", "thigh", "upleg", "upperleg"), side)
        knee = find(("knee", "lowleg", "lowerleg"), side)
        if hip >= 0:
            p.pose[hip, 0] += hip_flex
        if knee >= 0:
            p.pose[knee, 0] += knee_flex
    head = find(("head",), "")
    if head >= 0:
        p.pose[head, 1] += 0.35
        p.pose[head, 0] += 0.08
    spines = [j for j, n in enumerate(names) if "spine" in name_tokens(n) or "chest" in name_tokens(n)]
    for j in spines:  # a slight torso twist towards the raised knee
        p.pose[j, 1] += -0.12 / max(len(spines), 1)
    for j, n in enumerate(names):
        t = set(name_tokens(n))
        if t & {"index", "middle", "ring", "pinky"} and not t & {"meta", "metacarpal"}:
            p.pose[j, 0] += 0.25
