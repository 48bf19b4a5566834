"""2D keypoint formats, their files, and the model points each detector keypoint stands for.

Detector keypoints are not model joints: a detector's "hip" is where annotators click on a hip in a
photo, not the anatomical hip-joint centre, and OpenPose's "neck" is a shoulder midpoint. So every
detector keypoint maps to a *model point* built from the model's own keypoint regressors (surface
points trained for COCO semantics), vertices near a rest-space location, joints or end sites:

* ``("kp", name, w)``: the model's keypoint regressor row ``name``;
* ``("joint", name, w)``: a joint origin; ``("end", name, w)``: an end site (a point in a joint frame);
* ``("near", [(kp, w), ...], w)``: the template vertex nearest to an affine combination of model
  keypoints at rest (eye corners, mouth corners: surface points that follow the face).

Each keypoint lists alternatives; the first one the model can resolve is used (the test model has
only five regressors, so most points fall back to joints). A keypoint nothing resolves is dropped
and reported. Weights ``w`` of a definition sum to one (the point is an affine combination).

Formats: ``coco17``, ``coco23`` (COCO-17 + the 6 COCO-WholeBody foot points, the default body's own
set), ``body25`` (OpenPose), ``blazepose33`` (MediaPipe Pose). Files: see :func:`parse_keypoints`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import (
    DegenerateKeypointsError,
    KeypointCountError,
    KeypointFileError,
    NoVisibleKeypointsError,
    PersonTooSmallError,
)
from .points import BodyPoints

__all__ = [
    "FORMATS",
    "MIN_PERSON_PX",
    "Keypoints2D",
    "load_keypoints",
    "model_points",
    "parse_keypoints",
    "validate_keypoints",
]

MIN_PERSON_PX = 64.0

COCO17 = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
]
FEET6 = ["left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel"]
BODY25 = [
    "nose",
    "neck",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "mid_hip",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_eye",
    "left_eye",
    "right_ear",
    "left_ear",
    "left_big_toe",
    "left_small_toe",
    "left_heel",
    "right_big_toe",
    "right_small_toe",
    "right_heel",
]
BLAZEPOSE33 = [
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
]
FORMATS: dict[str, list[str]] = {
    "coco17": COCO17,
    "coco23": COCO17 + FEET6,
    "body25": BODY25,
    "blazepose33": BLAZEPOSE33,
}
ALIASES = {
    "coco": "coco17",
    "coco_wholebody_body": "coco23",
    "openpose": "body25",
    "openpose_body25": "body25",
    "body_25": "body25",
    "blazepose": "blazepose33",
    "mediapipe": "blazepose33",
    "mediapipe33": "blazepose33",
}

# joint / end-site fallbacks by side ("{s}" -> l / r)
_JOINT_FALLBACK = {
    "shoulder": ["shoulder_{s}", "upperarm_{s}"],
    "elbow": ["elbow_{s}", "forearm_{s}"],
    "wrist": ["wrist_{s}", "hand_{s}"],
    "hip": ["hip_{s}", "thigh_{s}"],
    "knee": ["knee_{s}", "calf_{s}"],
    "ankle": ["talocrural_{s}", "ankle_{s}", "foot_{s}"],
    "big_toe": ["toe_end_{s}", "toe_{s}_end", "ball_{s}"],
    "small_toe": ["toe_end_{s}", "toe_{s}_end", "ball_{s}"],
    "heel": ["subtalar_{s}", "talocrural_{s}", "ankle_{s}"],
    "pinky": ["pinky_01_{s}", "hand_{s}_end"],
    "index": ["index_01_{s}", "hand_{s}_end"],
    "thumb": ["thumb_03_{s}", "hand_{s}_end"],
    "eye": ["eye_{s}"],
}

# relative weight of each detector keypoint (derived / loosely defined points count less)
_AUX_WEIGHT = {
    "neck": 0.5,
    "mid_hip": 0.5,
    "left_eye_inner": 0.3,
    "left_eye_outer": 0.3,
    "right_eye_inner": 0.3,
    "right_eye_outer": 0.3,
    "mouth_left": 0.3,
    "mouth_right": 0.3,
    "left_pinky": 0.5,
    "right_pinky": 0.5,
    "left_index": 0.5,
    "right_index": 0.5,
    "left_thumb": 0.5,
    "right_thumb": 0.5,
}

TORSO = ("left_shoulder", "right_shoulder", "left_hip", "right_hip")


def _side_name(name: str) -> tuple[str | None, str]:
    for prefix, s in (("left_", "l"), ("right_", "r")):
        if name.startswith(prefix):
            return s, name[len(prefix) :]
    return None, name


def _definitions(name: str) -> list[list[tuple]]:
    """Alternative model-point definitions for a detector keypoint name."""
    side, base = _side_name(name)
    other = {"l": "right", "r": "left"}.get(side or "", "")
    own = {"l": "left", "r": "right"}.get(side or "", "")
    alts: list[list[tuple]] = []
    if name == "neck":
        alts.append([("kp", "left_shoulder", 0.5), ("kp", "right_shoulder", 0.5)])
        alts.append([("joint", "neck_01", 1.0)])
        alts.append([("joint", "neck", 1.0)])
        return alts
    if name == "mid_hip":
        alts.append([("kp", "left_hip", 0.5), ("kp", "right_hip", 0.5)])
        alts.append([("joint", "pelvis", 1.0)])
        return alts
    if base in ("eye_inner", "eye_outer"):
        t = 0.22 if base == "eye_inner" else -0.22
        alts.append([("near", [(f"{own}_eye", 1.0 - t), (f"{other}_eye", t)], 1.0)])
        alts.append([("kp", f"{own}_eye", 1.0)])
        return alts
    if name in ("mouth_left", "mouth_right"):
        s_own, s_other = ("left", "right") if name == "mouth_left" else ("right", "left")
        # ≈ nose + 0.8·(nose − mid-eyes) + 0.35·(own eye − other eye)
        alts.append([("near", [("nose", 1.8), (f"{s_own}_eye", -0.05), (f"{s_other}_eye", -0.75)], 1.0)])
        return alts
    if name == "left_foot_index" or name == "right_foot_index":
        alts.append([("kp", f"{own}_big_toe", 1.0)])
        base = "big_toe"
    alts.append([("kp", name, 1.0)])
    if base == "nose":
        alts.append([("joint", "head", 1.0)])
    if side is not None:
        for cand in _JOINT_FALLBACK.get(base, []):
            nm = cand.format(s=side)
            alts.append([("joint", nm, 1.0)])
            alts.append([("end", nm, 1.0)])
    return alts


def _resolve_term(model, term) -> tuple[list, list] | None:
    """(vertex terms [(v, w)], fixed terms [(joint, rest position, w)]) or None if unresolvable."""
    kind, ref, w = term
    if kind == "kp":
        if ref not in model.keypoint_names or model.keypoint_regressor is None:
            return None
        row = model.keypoint_regressor[model.keypoint_names.index(ref)]
        V = model.num_vertices
        vs = np.nonzero(row[:V])[0]
        js = np.nonzero(row[V:])[0]
        vt = [(int(v), w * float(row[v])) for v in vs]
        ft = [(int(j), model.joint_rest_matrices[j, :3, 3], w * float(row[V + j])) for j in js]
        return vt, ft
    if kind == "joint":
        if ref not in model.joint_names:
            return None
        j = model.joint_names.index(ref)
        return [], [(j, model.joint_rest_matrices[j, :3, 3], w)]
    if kind == "end":
        if ref not in model.end_site_names:
            return None
        e = model.end_site_names.index(ref)
        j = int(model.end_site_parents[e])
        rest = model.joint_rest_matrices[j] @ np.append(model.end_site_offsets[e], 1.0)
        return [], [(j, rest[:3], w)]
    if kind == "near":
        if model.keypoint_regressor is None or any(k not in model.keypoint_names for k, _ in ref):
            return None
        rest_kp = model.regress_keypoints(model.template, model.joint_rest_matrices[:, :3, 3])
        target = sum(c * rest_kp[model.keypoint_names.index(k)] for k, c in ref)
        parts = model.metadata.get("vertex_parts", {})
        lo, hi = parts.get("body", [0, model.num_vertices])
        d = np.linalg.norm(model.template[lo:hi].astype(np.float64) - target, axis=1)
        return [(int(lo + np.argmin(d)), w)], []
    raise ValueError(f"unknown model-point term {kind!r}")


def model_points(model, fmt: str, base_rest: np.ndarray | None = None) -> tuple[BodyPoints, np.ndarray, list[str]]:
    """(BodyPoints for the format's keypoints, per-keypoint weight (N,), names not resolvable).

    ``base_rest``: the rest surface the points follow (default: the template; the fitter passes the
    template with the kept expression)."""
    names = FORMATS[_format_name(fmt)]
    vterms: list[tuple[int, int, float]] = []
    fterms: list[tuple[int, int, np.ndarray, float]] = []
    weights = np.zeros(len(names))
    missing: list[str] = []
    for i, name in enumerate(names):
        for alt in _definitions(name):
            resolved = [_resolve_term(model, t) for t in alt]
            if any(r is None for r in resolved):
                continue
            for vt, ft in resolved:  # type: ignore[misc]
                vterms.extend((i, v, w) for v, w in vt)
                fterms.extend((i, j, x, w) for j, x, w in ft)
            weights[i] = _AUX_WEIGHT.get(name, 1.0)
            break
        else:
            missing.append(name)
    vt = None
    if vterms:
        a = np.array(vterms, dtype=np.float64)
        vt = (a[:, 0].astype(np.int64), a[:, 1].astype(np.int64), a[:, 2])
    ft = None
    if fterms:
        ft = (
            np.array([t[0] for t in fterms]),
            np.array([t[1] for t in fterms]),
            np.array([t[2] for t in fterms]),
            np.array([t[3] for t in fterms]),
        )
    return BodyPoints(model, len(names), vt, ft, base_rest=base_rest), weights, missing


# ---------------------------------------------------------------------- 2D keypoints and their files
@dataclass
class Keypoints2D:
    """Detector keypoints of one person: pixels (N, 2), confidence (N,) in [0, 1] (0 = not visible)."""

    format: str
    xy: np.ndarray
    confidence: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return FORMATS[self.format]

    @property
    def visible(self) -> np.ndarray:
        return self.confidence > 0

    def bbox(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the visible keypoints."""
        p = self.xy[self.visible]
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())

    def height_px(self) -> float:
        x0, y0, x1, y1 = self.bbox()
        return max(y1 - y0, x1 - x0)

    def to_dict(self) -> dict[str, Any]:
        flat = np.column_stack([self.xy, self.confidence]).reshape(-1)
        return {"format": self.format, "keypoints": [float(v) for v in flat]}


def _format_name(fmt: str) -> str:
    f = str(fmt).strip().lower()
    f = ALIASES.get(f, f)
    if f not in FORMATS:
        raise KeypointFileError(f"unknown keypoint format {fmt!r} (known: {', '.join(FORMATS)})")
    return f


def _triplets(values: Any, n: int, fmt: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Flat [x, y, v, ...] or [[x, y(, z)(, v)], ...] -> (xy (n, 2), confidence (n,))."""
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise KeypointFileError(f"{where}: keypoints must be numbers") from None
    if arr.ndim == 1:
        if arr.size == 2 * n:
            arr = np.column_stack([arr.reshape(n, 2), np.full(n, 2.0)])
        elif arr.size != 3 * n:
            raise KeypointCountError(
                f"{where}: {fmt} needs {n} keypoints ({3 * n} numbers x, y, v), got {arr.size} numbers"
            )
        arr = arr.reshape(n, 3)
    elif arr.ndim == 2:
        if arr.shape[0] != n:
            raise KeypointCountError(f"{where}: {fmt} needs {n} keypoints, got {arr.shape[0]}")
        if arr.shape[1] == 2:
            arr = np.column_stack([arr, np.full(n, 2.0)])
        elif arr.shape[1] == 4:  # x, y, z, visibility (BlazePose landmarks)
            arr = arr[:, [0, 1, 3]]
        elif arr.shape[1] != 3:
            raise KeypointFileError(f"{where}: each keypoint needs 2-4 numbers, got {arr.shape[1]}")
    else:
        raise KeypointFileError(f"{where}: keypoints must be a flat list or a list of lists")
    xy = arr[:, :2].copy()
    conf = arr[:, 2].copy()
    bad = ~np.isfinite(xy).all(axis=1) | ~np.isfinite(conf)
    conf[bad] = 0.0
    xy[bad] = 0.0
    if fmt in ("coco17", "coco23"):
        conf = np.where(conf > 0, 1.0, 0.0)  # COCO flags 0/1/2: 1 = labelled but occluded, still a position
    conf = np.clip(conf, 0.0, 1.0)
    return xy, conf


def _largest(people: list[tuple[np.ndarray, np.ndarray]]) -> tuple[int, list[str]]:
    areas = []
    for xy, conf in people:
        p = xy[conf > 0]
        areas.append(0.0 if len(p) < 2 else float(np.ptp(p[:, 0]) * np.ptp(p[:, 1]) + np.ptp(p[:, 1])))
    best = int(np.argmax(areas))
    notes = [] if len(people) == 1 else [f"{len(people)} people in the keypoints file; using the largest (#{best})"]
    return best, notes


def parse_keypoints(data: Any, fmt: str | None = None, image_size: tuple[int, int] | None = None) -> Keypoints2D:
    """Keypoints of one person from a parsed JSON value.

    Accepted layouts:

    * ``{"format": "coco17" | "coco23" | "body25" | "blazepose33", "keypoints": [...]}`` with a
      flat ``[x1, y1, v1, ...]`` list or ``[[x, y(, z)(, v)], ...]``; optional ``"normalized": true``
      (coordinates in 0..1 of the image, as MediaPipe returns them);
    * COCO annotations ``{"annotations": [{"keypoints": [...]}, ...]}`` (coco17);
    * OpenPose ``{"people": [{"pose_keypoints_2d": [...]}, ...]}`` (body25);
    * a bare list of 33 ``[x, y, z, visibility]`` BlazePose landmarks.

    Several people: the largest (by keypoint bounding box) is used and ``notes`` says so.
    """
    people: list[tuple[np.ndarray, np.ndarray]] = []
    normalized = False
    if isinstance(data, list):
        f = _format_name(fmt or "blazepose33")
        people.append(_triplets(data, len(FORMATS[f]), f, "keypoints"))
    elif isinstance(data, dict):
        normalized = bool(data.get("normalized", False))
        if "people" in data:
            f = _format_name(fmt or data.get("format", "body25"))
            plist = data["people"]
            if not isinstance(plist, list) or not plist:
                raise NoVisibleKeypointsError("the OpenPose file lists no people")
            for i, person in enumerate(plist):
                if not isinstance(person, dict) or "pose_keypoints_2d" not in person:
                    raise KeypointFileError(f"people[{i}] has no 'pose_keypoints_2d'")
                people.append(_triplets(person["pose_keypoints_2d"], len(FORMATS[f]), f, f"people[{i}]"))
        elif "annotations" in data:
            f = _format_name(fmt or data.get("format", "coco17"))
            anns = data["annotations"]
            if not isinstance(anns, list) or not anns:
                raise NoVisibleKeypointsError("the COCO file lists no annotations")
            for i, ann in enumerate(anns):
                if not isinstance(ann, dict) or "keypoints" not in ann:
                    raise KeypointFileError(f"annotations[{i}] has no 'keypoints'")
                people.append(_triplets(ann["keypoints"], len(FORMATS[f]), f, f"annotations[{i}]"))
        elif "keypoints" in data:
            if "format" not in data and fmt is None:
                raise KeypointFileError("the keypoints file has no 'format' (coco17, coco23, body25, blazepose33)")
            f = _format_name(fmt or data["format"])
            kp = data["keypoints"]
            many = isinstance(kp, list) and kp and isinstance(kp[0], list) and isinstance(kp[0][0], list)
            for i, one in enumerate(kp if many else [kp]):
                people.append(_triplets(one, len(FORMATS[f]), f, f"keypoints[{i}]" if many else "keypoints"))
        else:
            raise KeypointFileError(
                "unknown keypoints layout: expected 'keypoints' (+ 'format'), "
                "'people' (OpenPose) or 'annotations' (COCO)"
            )
    else:
        raise KeypointFileError("keypoints must be a JSON object or list")
    best, notes = _largest(people)
    xy, conf = people[best]
    if normalized:
        if image_size is None:
            raise KeypointFileError("normalized keypoints need the image size")
        xy = xy * np.array([image_size[0], image_size[1]], dtype=np.float64)
    return Keypoints2D(f, xy, conf, notes)


def load_keypoints(path: str | Path, image_size: tuple[int, int] | None = None) -> Keypoints2D:
    """Read a keypoints JSON file (see :func:`parse_keypoints`)."""
    path = Path(path)
    if not path.is_file():
        raise KeypointFileError(f"keypoints file not found: {path}")
    try:
        if path.stat().st_size > 64 * 1024 * 1024:
            raise KeypointFileError(f"keypoints file is too large: {path}")
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise KeypointFileError(f"keypoints file {path.name} is not valid JSON: {exc}") from None
    return parse_keypoints(data, image_size=image_size)


def validate_keypoints(kp: Keypoints2D, image_size: tuple[int, int] | None = None) -> None:
    """Raise the typed error for unusable keypoints (none visible, all on one spot, too small)."""
    vis = kp.visible
    if not vis.any():
        raise NoVisibleKeypointsError("no keypoint is visible (all confidences are 0)")
    p = kp.xy[vis]
    if vis.sum() < 3:
        raise DegenerateKeypointsError(f"only {int(vis.sum())} keypoint(s) visible; at least 3 are needed")
    spread = float(np.max(np.ptp(p, axis=0)))
    if spread < 1.0:
        raise DegenerateKeypointsError("all visible keypoints are on one spot")
    h = kp.height_px()
    if h < MIN_PERSON_PX:
        raise PersonTooSmallError(f"the person is {h:.0f} px tall; at least {MIN_PERSON_PX:.0f} px are needed")
    if image_size is not None:
        w, hh = image_size
        inside = (p[:, 0] > -w) & (p[:, 0] < 2 * w) & (p[:, 1] > -hh) & (p[:, 1] < 2 * hh)
        if not inside.all():
            raise KeypointFileError("keypoints lie far outside the image: wrong image or coordinates?")
    if not math.isfinite(h):
        raise DegenerateKeypointsError("keypoints are not finite")
