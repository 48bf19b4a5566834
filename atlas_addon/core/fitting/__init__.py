"""Single-image fitting, bpy-free (issue 12; docs/fitting.md).

    from atlas_addon.core.fitting import FitInputs, fit, load_keypoints
    kp = load_keypoints("person.json")
    result = fit(model, FitInputs(kp, width, height, mask=mask), render=my_renderer)
    result.params, result.camera, result.keypoint_error_px, result.mask_iou

``render(vertices, camera) -> triangle ids`` is any renderer (the add-on binds Blender's Workbench
in ``atlas_addon.fit.render``); without it (or without a mask) the surface shape stays at the prior.
"""

from .camera import SENSOR_MM, Camera, default_camera_matrix, focal_mm_to_px, focal_px_to_mm
from .keypoint_maps import FORMATS, MIN_PERSON_PX, Keypoints2D, load_keypoints, model_points, parse_keypoints
from .metrics import pa_error_mm, procrustes
from .points import BodyEval, BodyPoints, evaluate_body
from .solver import FitInputs, FitProgress, FitResult, FitSettings, Renderer, fit, fit_pose_joints, iter_fit

__all__ = [
    "FORMATS",
    "MIN_PERSON_PX",
    "SENSOR_MM",
    "BodyEval",
    "BodyPoints",
    "Camera",
    "FitInputs",
    "FitProgress",
    "FitResult",
    "FitSettings",
    "Keypoints2D",
    "Renderer",
    "default_camera_matrix",
    "evaluate_body",
    "fit",
    "fit_pose_joints",
    "focal_mm_to_px",
    "focal_px_to_mm",
    "iter_fit",
    "load_keypoints",
    "model_points",
    "pa_error_mm",
    "parse_keypoints",
    "procrustes",
]
