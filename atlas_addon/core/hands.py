"""Hand poses: named presets, blending, and the hand-pose basis (no bpy).

A hand is found by joint names (``thumb``/``index``/``middle``/``ring``/``pinky`` tokens on one
side, metacarpals by ``meta``/``metacarpal``), so any model whose fingers are named the usual way
gets the presets. Poses follow the frame rule of the built-in skeleton (docs/skeleton.md): a
positive rotation about a finger joint's X axis curls it toward the palm, Z is the side bend
(spread), Y the twist. Presets are defined once for the **left** hand, per finger, in those terms;
the right hand is their mirror image ((a, b, c) -> (a, -b, -c), the model's mirror rule).

Presets (:data:`PRESETS`): ``relaxed`` (the natural rest cascade), ``fist``, ``open`` (extended
and spread), ``point`` (index out), ``pinch`` (thumb tip on index tip: the thumb is solved on the
identity's own hand so the tips meet), ``grip`` (wrapped around a ~4 cm handle) and ``flat``
(straight, together). Every preset is clipped to the model's pose limits.

The hand-pose basis of a model (format block ``hand_pca_<side>``: joints, mean, components; pose =
mean + coefficients · components) is what the sliders drive. :func:`build_hand_basis` makes one
from the presets and plausible random poses around them (deterministic for a seed): the built-in
body's block is generated with it by ``tools/build_default_model.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .naming import joint_side, name_tokens
from .params import Params

__all__ = [
    "FINGERS",
    "PRESETS",
    "FingerPose",
    "HandLayout",
    "apply_hand_pose",
    "build_hand_basis",
    "hand_basis",
    "hand_layout",
    "hand_pose_from_coefficients",
    "preset_pose",
    "project_to_basis",
]

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
PRESETS = ("relaxed", "fist", "open", "point", "pinch", "grip", "flat")
SIDES = {"left": "L", "right": "R", "L": "L", "R": "R", "l": "L", "r": "R"}
MIRROR = np.array([1.0, -1.0, -1.0])  # left pose (a, b, c) -> right pose (a, -b, -c)


@dataclass(frozen=True)
class FingerPose:
    """One finger of a preset (left hand, radians).

    ``curl``: X rotation of each joint from the base: long fingers (metacarpal, knuckle, middle,
    end joint), thumb (base, middle, end). ``spread``: side bend of the knuckle away from the
    middle finger (thumb: away from the palm). ``twist``: Y rotation of the base joint (thumb
    opposition).
    """

    curl: tuple[float, ...]
    spread: float = 0.0
    twist: float = 0.0


def _long(meta: float, mcp: float, pip: float, dip: float, spread: float = 0.0) -> FingerPose:
    return FingerPose((meta, mcp, pip, dip), spread)


# The presets, left hand. Long fingers cascade (the pinky curls most), as real hands do.
_TABLE: dict[str, dict[str, FingerPose]] = {
    "flat": {
        "thumb": FingerPose((0.15, 0.0, 0.0), spread=-0.35),
        "index": _long(0.0, -0.05, 0.0, 0.0, -0.04),
        "middle": _long(0.0, -0.05, 0.0, 0.0),
        "ring": _long(0.0, -0.05, 0.0, 0.0, -0.04),
        "pinky": _long(0.0, -0.05, 0.0, 0.0, -0.06),
    },
    "relaxed": {
        "thumb": FingerPose((0.25, 0.2, 0.3), spread=0.05, twist=0.1),
        "index": _long(0.0, 0.3, 0.45, 0.25, 0.03),
        "middle": _long(0.02, 0.4, 0.55, 0.3),
        "ring": _long(0.05, 0.5, 0.6, 0.32, 0.03),
        "pinky": _long(0.1, 0.6, 0.65, 0.35, 0.06),
    },
    "fist": {
        "thumb": FingerPose((0.7, 0.55, 0.7), spread=0.25, twist=0.3),
        "index": _long(0.05, 1.45, 1.65, 1.05),
        "middle": _long(0.1, 1.5, 1.7, 1.05),
        "ring": _long(0.15, 1.5, 1.7, 1.05),
        "pinky": _long(0.25, 1.5, 1.65, 1.0),
    },
    "open": {
        "thumb": FingerPose((-0.35, -0.1, 0.0), spread=-0.4, twist=-0.1),
        "index": _long(0.0, -0.1, 0.0, 0.0, 0.3),
        "middle": _long(0.0, -0.1, 0.0, 0.0),
        "ring": _long(0.0, -0.1, 0.0, 0.0, 0.25),
        "pinky": _long(0.0, -0.1, 0.0, 0.0, 0.35),
    },
    "point": {
        "thumb": FingerPose((0.6, 0.45, 0.5), spread=0.2, twist=0.25),
        "index": _long(0.0, 0.0, 0.05, 0.0),
        "middle": _long(0.1, 1.45, 1.65, 1.0),
        "ring": _long(0.15, 1.5, 1.7, 1.0),
        "pinky": _long(0.25, 1.5, 1.65, 1.0),
    },
    "pinch": {  # the thumb is solved so its tip meets the index tip (see preset_pose)
        "thumb": FingerPose((0.45, 0.25, 0.35), spread=0.2, twist=0.3),
        "index": _long(0.02, 0.75, 0.85, 0.45),
        "middle": _long(0.05, 0.55, 0.65, 0.35),
        "ring": _long(0.08, 0.6, 0.7, 0.38),
        "pinky": _long(0.12, 0.7, 0.75, 0.4),
    },
    "grip": {
        "thumb": FingerPose((0.55, 0.35, 0.4), spread=0.35, twist=0.35),
        "index": _long(0.02, 0.85, 1.1, 0.6),
        "middle": _long(0.05, 0.9, 1.15, 0.6),
        "ring": _long(0.1, 0.95, 1.15, 0.6),
        "pinky": _long(0.18, 1.0, 1.1, 0.55),
    },
}


@dataclass(frozen=True)
class HandLayout:
    """The joints of one hand, found by name.

    ``fingers`` maps a finger to its joint chain from the base (long fingers: metacarpal first when
    the model has one). ``joints`` lists every hand joint in joint order (the basis block order).
    ``spread_sign`` turns a "spread away from the middle finger" angle into the knuckle's Z
    rotation. ``tips`` are point indices (joint, or num_joints + end site) of the fingertips.
    """

    side: str
    wrist: int
    fingers: dict[str, tuple[int, ...]]
    has_meta: dict[str, bool]
    joints: tuple[int, ...]
    spread_sign: dict[str, float]
    tips: dict[str, int]


def _side(side: str) -> str:
    try:
        return SIDES[side]
    except KeyError:
        raise ValueError(f"hand side must be 'left' or 'right', got {side!r}") from None


def hand_layout(model, side: str) -> HandLayout | None:
    """The hand of ``side`` ("left"/"right") on ``model``, or None if its fingers are not found."""
    s = _side(side)
    J = model.num_joints
    par = model.joint_parents
    chains: dict[str, list[int]] = {}
    for j, n in enumerate(model.joint_names):
        t = set(name_tokens(n))
        if joint_side(n) != s or "end" in t:
            continue
        for f in FINGERS:
            if f in t:
                chains.setdefault(f, []).append(j)
    if set(chains) != set(FINGERS):
        return None
    fingers = {f: tuple(sorted(js)) for f, js in chains.items()}
    # the wrist: the common parent of the finger bases
    bases = {int(par[js[0]]) for js in fingers.values()}
    if len(bases) != 1:
        return None
    wrist = bases.pop()
    meta = {f: bool({"meta", "metacarpal"} & set(name_tokens(model.joint_names[js[0]]))) for f, js in fingers.items()}
    joints = tuple(sorted(j for js in fingers.values() for j in js))
    T, R = model.rest.translations, model.rest.rotations
    knuckle = {f: js[1] if meta[f] and len(js) > 1 else js[0] for f, js in fingers.items()}
    sign: dict[str, float] = {}
    for f in FINGERS:
        k = knuckle[f]
        if f == "middle":
            sign[f] = 0.0
            continue
        ref = knuckle["index"] if f == "thumb" else knuckle["middle"]
        d = T[k] - T[ref]
        x = R[k][:, 0]
        # +Z rotation moves the child (on +Y) towards -X: spread away from ref means -sign(x . d)
        sign[f] = -float(np.sign(x @ d)) or 1.0
    tips: dict[str, int] = {}
    for f, js in fingers.items():
        last = js[-1]
        tip = last
        for k, p in enumerate(model.end_site_parents):
            if int(p) == last:
                tip = J + k
        tips[f] = tip
    return HandLayout(s, wrist, fingers, meta, joints, sign, tips)


def _limits(model) -> tuple[np.ndarray, np.ndarray]:
    if "pose_limit_min" in model.arrays:
        return (
            np.asarray(model.arrays["pose_limit_min"], dtype=np.float64),
            np.asarray(model.arrays["pose_limit_max"], dtype=np.float64),
        )
    J = model.num_joints
    return np.full((J, 3), -np.pi), np.full((J, 3), np.pi)


def _table_pose(model, lay: HandLayout, name: str) -> np.ndarray:
    """(J, 3) pose of a table preset on the hand's joints (left-hand values, mirrored for R)."""
    pose = np.zeros((model.num_joints, 3))
    for f, fp in _TABLE[name].items():
        js = lay.fingers[f]
        curl = list(fp.curl)
        if f != "thumb" and not lay.has_meta[f]:
            curl = curl[1:]  # no metacarpal joint: the table's first value is skipped
        for k, j in enumerate(js):
            pose[j, 0] = curl[k] if k < len(curl) else curl[-1]
        base = js[1] if f != "thumb" and lay.has_meta[f] and len(js) > 1 else js[0]
        # spread is a physical direction (the sign comes from each hand's own geometry, so the
        # right hand's is already mirrored); twist follows the mirror rule (Y negated on the right)
        pose[base, 2] = lay.spread_sign[f] * fp.spread
        pose[base, 1] = fp.twist if lay.side == "L" else -fp.twist
    return pose


def _clip(model, pose: np.ndarray, joints) -> np.ndarray:
    lo, hi = _limits(model)
    out = pose.copy()
    j = np.asarray(joints, dtype=np.int64)
    out[j] = np.clip(out[j], lo[j], hi[j])
    return out


def _points(model, params: Params) -> np.ndarray:
    st = model.skeleton(params)
    if model.end_site_parents.size:
        return np.concatenate([st.translations, model.end_site_positions(st)])
    return st.translations


def _solve_pinch(model, lay: HandLayout, pose: np.ndarray, identity: Params) -> np.ndarray:
    """Adjust the thumb (base X/Y/Z, middle X, end X) so its tip touches the index fingertip."""
    thumb = lay.fingers["thumb"]
    dofs = [(thumb[0], 0), (thumb[0], 1), (thumb[0], 2)] + [(j, 0) for j in thumb[1:]]
    lo, hi = _limits(model)
    base = identity.resolved(model)
    base.global_rotation[:] = 0.0
    base.global_translation[:] = 0.0

    def gap(x: np.ndarray) -> np.ndarray:
        q = base.copy()
        q.pose = pose.copy()
        for (j, c), v in zip(dofs, x):
            q.pose[j, c] = v
        pts = _points(model, q)
        return pts[lay.tips["thumb"]] - pts[lay.tips["index"]]

    x = np.array([pose[j, c] for j, c in dofs])
    xl = np.array([lo[j, c] for j, c in dofs])
    xh = np.array([hi[j, c] for j, c in dofs])
    lam = 1e-3  # damped least squares from the table's thumb: the nearest thumb pose that touches
    for _ in range(40):
        r = gap(x)
        h = 1e-6
        Jm = np.stack([(gap(x + h * e) - gap(x - h * e)) / (2 * h) for e in np.eye(x.size)], axis=1)
        step = -np.linalg.solve(Jm.T @ Jm + lam * np.eye(x.size), Jm.T @ r)
        x_new = np.clip(x + step, xl, xh)
        if np.abs(x_new - x).max() < 1e-10:
            break
        x = x_new
    out = pose.copy()
    for (j, c), v in zip(dofs, x):
        out[j, c] = v
    return out


def preset_pose(model, side: str, name: str, identity: Params | None = None) -> np.ndarray:
    """(J, 3) pose with the preset on one hand (zeros elsewhere), clipped to the pose limits.
    ``identity`` (skeleton latents / attributes) shapes the hand the pinch is solved on."""
    name = name.lower()
    if name == "spread":
        name = "open"
    if name == "rest":  # every finger joint at zero: the model's rest hand
        if hand_layout(model, side) is None:
            raise ValueError(f"model '{model.name}' has no recognisable {side} hand")
        return np.zeros((model.num_joints, 3))
    if name not in _TABLE:
        raise ValueError(f"unknown hand pose {name!r} (presets: {', '.join(PRESETS)})")
    lay = hand_layout(model, side)
    if lay is None:
        raise ValueError(f"model '{model.name}' has no recognisable {side} hand")
    pose = _clip(model, _table_pose(model, lay, name), lay.joints)
    if name == "pinch":
        pose = _clip(model, _solve_pinch(model, lay, pose, identity or Params()), lay.joints)
    return pose


def hand_basis(model, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(joints (n,), mean (n, 3), components (c, n, 3)) of the model's hand-pose basis, or None."""
    block = model.hand_pca("left" if _side(side) == "L" else "right")
    if block is None:
        return None
    joints, mean, comps = block
    return joints, mean.reshape(-1, 3), comps.reshape(comps.shape[0], -1, 3)


def hand_pose_from_coefficients(model, side: str, coefficients) -> np.ndarray:
    """(J, 3) pose of the hand from basis coefficients (mean + c · components), zeros elsewhere."""
    basis = hand_basis(model, side)
    if basis is None:
        raise ValueError(f"model '{model.name}' has no hand-pose basis (format block hand_pca_*)")
    joints, mean, comps = basis
    c = np.asarray(coefficients, dtype=np.float64).reshape(-1)
    if c.size > comps.shape[0]:
        raise ValueError(f"{c.size} coefficients for a {comps.shape[0]}-component hand basis")
    pose = np.zeros((model.num_joints, 3))
    pose[joints] = mean + np.tensordot(c, comps[: c.size], axes=(0, 0))
    return pose


def project_to_basis(model, side: str, pose: np.ndarray) -> np.ndarray:
    """Least-squares coefficients of a hand pose (J, 3) in the model's basis."""
    basis = hand_basis(model, side)
    if basis is None:
        raise ValueError(f"model '{model.name}' has no hand-pose basis")
    joints, mean, comps = basis
    A = comps.reshape(comps.shape[0], -1)
    d = (np.asarray(pose, dtype=np.float64)[joints] - mean).reshape(-1)
    return np.linalg.lstsq(A.T, d, rcond=None)[0]


def apply_hand_pose(model, params: Params, side: str, name_or_coefficients, amount: float = 1.0) -> Params:
    """Copy of ``params`` whose ``side`` hand blends from its current pose towards a preset (name)
    or a basis pose (coefficients) by ``amount`` (0 = unchanged, 1 = the pose; per-angle blend,
    clipped to the pose limits). The rest of the body is untouched."""
    p = params.resolved(model)
    lay = hand_layout(model, side)
    if lay is None:
        raise ValueError(f"model '{model.name}' has no recognisable {side} hand")
    if isinstance(name_or_coefficients, str):
        target = preset_pose(model, side, name_or_coefficients, p)
        joints = np.array(lay.joints)
    else:
        target = hand_pose_from_coefficients(model, side, name_or_coefficients)  # raises without a basis
        basis = hand_basis(model, side)
        assert basis is not None
        joints = basis[0]
    a = float(amount)
    if not np.isfinite(a):
        raise ValueError("amount must be finite")
    blended = p.pose.copy()
    blended[joints] = (1.0 - a) * p.pose[joints] + a * target[joints]
    p.pose = _clip(model, blended, joints)
    return p


# ------------------------------------------------------------------------------------------------ basis
def _random_poses(model, lay: HandLayout, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, len(joints), 3) plausible left/right hand poses: random blends of the presets, each
    finger curled independently around the blend, with small spread/twist noise, inside the limits."""
    names = [p for p in PRESETS if p != "pinch"]
    tab = np.stack([_table_pose(model, lay, k)[list(lay.joints)] for k in names])  # (P, n, 3)
    pinch = preset_pose(model, "left" if lay.side == "L" else "right", "pinch")[list(lay.joints)]
    tab = np.concatenate([tab, pinch[None]])
    lo, hi = _limits(model)
    jl = np.array(lay.joints)
    local = {j: k for k, j in enumerate(lay.joints)}
    out = np.empty((n, len(lay.joints), 3))
    for i in range(n):
        w = rng.dirichlet(np.full(tab.shape[0], 0.35))
        pose = np.tensordot(w, tab, axes=(0, 0))
        for f in FINGERS:  # independent per-finger curl: fingers do not move in lockstep
            ks = [local[j] for j in lay.fingers[f]]
            pose[ks, 0] += rng.normal(0.0, 0.25) * np.linspace(1.0, 0.7, len(ks))
            pose[ks, 0] = np.clip(pose[ks, 0], -0.2, None)
        pose[:, 1:] += rng.normal(0.0, 0.03, (pose.shape[0], 2))
        out[i] = np.clip(pose, lo[jl], hi[jl])
    return out


def build_hand_basis(
    model, components: int = 9, samples: int = 4000, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict]:
    """(arrays of the ``hand_pca_left``/``hand_pca_right`` blocks (format §4.11), info) for a model.

    Poses: the presets plus ``samples`` random plausible poses (:func:`_random_poses`); PCA of the
    left hand's joint angles; components scaled to unit variance (a coefficient of 1 is one
    standard deviation of the training poses) with a deterministic sign (the largest entry
    positive, so component 0 is "curl" on the default body). The right block is the mirror image
    (same coefficients give mirrored poses). Deterministic for ``seed``.
    """
    lay = hand_layout(model, "left")
    rlay = hand_layout(model, "right")
    if lay is None or rlay is None:
        raise ValueError(f"model '{model.name}' has no recognisable hands")
    rng = np.random.default_rng(seed)
    X = _random_poses(model, lay, samples, rng).reshape(samples, -1)
    mean = X.mean(axis=0)
    _u, s, Vt = np.linalg.svd(X - mean, full_matrices=False)
    c = min(components, Vt.shape[0])
    std = s[:c] / np.sqrt(samples - 1)
    comps = Vt[:c] * std[:, None]
    for k in range(c):
        if comps[k, np.argmax(np.abs(comps[k]))] < 0:
            comps[k] *= -1.0
    explained = float((s[:c] ** 2).sum() / (s**2).sum())
    mir = model.mirror()
    jm = mir[1] if mir is not None else None
    right = np.array([jm[j] for j in lay.joints]) if jm is not None else np.array(rlay.joints)
    order = np.argsort(right)  # the right block lists its joints in joint order too
    flip = np.tile(MIRROR, len(lay.joints))
    out = {
        "hand_pca_left_joints": np.array(lay.joints, dtype=np.int32),
        "hand_pca_left_mean": mean.astype(np.float32),
        "hand_pca_left_components": comps.astype(np.float32),
        "hand_pca_right_joints": right[order].astype(np.int32),
        "hand_pca_right_mean": (mean * flip).reshape(-1, 3)[order].reshape(-1).astype(np.float32),
        "hand_pca_right_components": (comps * flip).reshape(c, -1, 3)[:, order].reshape(c, -1).astype(np.float32),
    }
    info = {
        "components": int(c),
        "samples": int(samples),
        "seed": int(seed),
        "explained_variance": round(explained, 6),
        "coefficient_unit": "one standard deviation of the training poses",
        "training": "tools/build_default_model.py via atlas_addon.core.hands.build_hand_basis: the hand "
        "presets plus random blends of them with independent per-finger curl, inside the pose limits",
    }
    return out, info
