"""Optional keypoint + person-mask detector: MediaPipe Pose 0.10.21 (offline, model_complexity=1).

mediapipe is **not** a dependency of the add-on (not in the extension, not needed by any test).
0.10.21 is the last release whose wheel carries the Pose models (later ones download them);
only ``model_complexity=1`` works offline. Install it next to bpy::

    .venv/bin/python -m pip install mediapipe==0.10.21

MediaPipe returns one person (the most prominent); its segmentation mask becomes the fit's mask
when no mask file is given.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import DetectionFailedError, DetectorUnavailableError
from ..core.fitting.keypoint_maps import Keypoints2D

__all__ = ["INSTALL_HINT", "detect", "detector_available"]

INSTALL_HINT = (
    "no keypoints were given and the optional detector is not installed: install it with "
    "'.venv/bin/python -m pip install mediapipe==0.10.21' (or into Blender's Python), "
    "or pass a keypoints file (COCO-17, OpenPose BODY_25 or BlazePose-33 JSON)"
)


def _import():
    try:
        import mediapipe as mp  # optional dependency, imported only when used
    except Exception as exc:  # noqa: BLE001 - any import failure means "not available"
        raise DetectorUnavailableError(f"{INSTALL_HINT} ({type(exc).__name__}: {exc})") from None
    if not hasattr(mp, "solutions") or not hasattr(mp.solutions, "pose"):
        raise DetectorUnavailableError(
            f"mediapipe {getattr(mp, '__version__', '?')} has no legacy Pose solution; {INSTALL_HINT}"
        )
    return mp


def detector_available() -> bool:
    try:
        _import()
        return True
    except DetectorUnavailableError:
        return False


def detect(rgb: np.ndarray, min_visibility: float = 0.5) -> tuple[Keypoints2D, np.ndarray | None]:
    """(BlazePose-33 keypoints in pixels, person mask or None) of the photo (H, W, 3) float in [0, 1].

    Landmarks with visibility below ``min_visibility`` get confidence 0 (MediaPipe also reports
    points outside the frame, e.g. hallucinated legs below a portrait)."""
    mp = _import()
    img = (np.clip(rgb[:, :, :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    h, w = img.shape[:2]
    with mp.solutions.pose.Pose(
        static_image_mode=True, model_complexity=1, enable_segmentation=True, min_detection_confidence=0.5
    ) as pose:
        res = pose.process(np.ascontiguousarray(img))
    if res.pose_landmarks is None:
        raise DetectionFailedError("the detector found no person in the photo")
    lm = res.pose_landmarks.landmark
    xy = np.array([[p.x * w, p.y * h] for p in lm], dtype=np.float64)
    vis = np.array([p.visibility for p in lm], dtype=np.float64)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
    conf = np.where((vis >= min_visibility) & inside, vis, 0.0)
    mask = None
    if res.segmentation_mask is not None:
        mask = np.asarray(res.segmentation_mask) > 0.5
        if not mask.any():
            mask = None
    notes = ["keypoints and mask from MediaPipe Pose 0.10.21 (one person)"]
    return Keypoints2D("blazepose33", xy, conf, notes), mask
