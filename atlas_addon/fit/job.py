"""A fit of one photo in Blender: read the inputs, run the core solver with Blender-rendered masks,
then (only on success) write the parameters onto the character and set up ``ATLAS_fit_camera``.

:func:`iter_fit_image` is the step generator the modal operator, ``api.fit_image`` and the headless
job share. Nothing in the user's data changes until the last step: cancelling (closing the
generator) or an error only removes the private render scene.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from .. import character
from ..core.errors import FitImageError, FocalLengthError
from ..core.fitting import FitInputs, FitProgress, FitResult, FitSettings, iter_fit, load_keypoints
from ..core.fitting.keypoint_maps import Keypoints2D
from ..core.fitting.overlay import draw_overlay
from ..core.params import Params
from . import detect, images
from .render import MaskRenderer, apply_camera

__all__ = [
    "CAMERA_NAME",
    "FitJob",
    "FitRequest",
    "apply_result",
    "iter_fit_image",
    "overlay_image",
    "prepare",
    "use_fit_camera",
]

CAMERA_NAME = "ATLAS_fit_camera"


@dataclass
class FitRequest:
    image: str
    mask: str | None = None
    keypoints: str | None = None
    focal_px: float | None = None  # None = estimate


@dataclass
class FitJob:
    """Inputs read from disk (or detected), the photo, and after the run the result."""

    request: FitRequest
    photo: np.ndarray
    inputs: FitInputs
    result: FitResult | None = None
    fitted_mask: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


def prepare(request: FitRequest, start: Params | None = None) -> FitJob:
    """Read and validate the photo, mask and keypoints (detector when no keypoints file)."""
    if not request.image:
        raise FitImageError("no image given")
    if request.focal_px is not None and not (math.isfinite(request.focal_px) and request.focal_px > 0):
        raise FocalLengthError(f"focal length must be a positive number of pixels, got {request.focal_px!r}")
    photo = images.read_image(request.image)
    h, w = photo.shape[:2]
    mask = images.read_mask(request.mask, (w, h)) if request.mask else None
    notes: list[str] = []
    if request.keypoints:
        kp = load_keypoints(bpy.path.abspath(request.keypoints), image_size=(w, h))
    else:
        kp, det_mask = detect.detect(photo)
        if mask is None and det_mask is not None and det_mask.shape == (h, w):
            mask = det_mask
            notes.append("mask from the detector")
    inputs = FitInputs(
        keypoints=kp,
        width=w,
        height=h,
        mask=mask,
        focal_px=request.focal_px,
        expression=None if start is None else start.expression,
        start=start,
    )
    return FitJob(request, photo, inputs, notes=notes)


def iter_fit_image(model, job: FitJob, settings: FitSettings | None = None) -> Generator[FitProgress, None, FitJob]:
    """Run the solver (yielding progress) with a private Workbench renderer; returns the job with
    its result and the final rendered mask. Closing the generator cancels cleanly."""
    inp = job.inputs
    with MaskRenderer(model, inp.width, inp.height) as render:
        result = yield from iter_fit(model, inp, render, settings)
        verts = model.forward(result.params).vertices
        job.fitted_mask = render(verts, result.camera) >= 0
    job.result = result
    result.fitted_mask = job.fitted_mask
    result.notes.extend(job.notes)
    return job


def overlay_image(job: FitJob) -> np.ndarray:
    r = job.result
    kp: Keypoints2D = job.inputs.keypoints
    return draw_overlay(job.photo, job.fitted_mask, kp.xy, kp.confidence > 0, r.projected_keypoints, job.inputs.mask)


def _camera_object(rig, scene) -> bpy.types.Object:
    cam = rig.atlas.fit.camera if rig is not None else None
    if cam is None or cam.type != "CAMERA" or cam.name not in bpy.data.objects:
        data = bpy.data.cameras.new(CAMERA_NAME)
        cam = bpy.data.objects.new(CAMERA_NAME, data)
        coll = rig.users_collection[0] if rig is not None and rig.users_collection else scene.collection
        coll.objects.link(cam)
    return cam


def apply_result(scene, rig, job: FitJob, model=None) -> bpy.types.Object:
    """Write the fitted parameters onto ``rig`` (expression kept) and set up the camera (lens,
    sensor, pose, the photo as background image). Returns the camera object. The scene's render
    settings and active camera are left alone (see :func:`use_fit_camera`)."""
    res = job.result
    model = model or character.model_for(rig)
    p = res.params.resolved(model)
    cur = character.get_params(rig, model)
    p.expression = cur.expression
    character.set_params(rig, p, model)
    cam = _camera_object(rig, scene)
    apply_camera(cam, res.camera)
    data = cam.data
    data.show_background_images = True
    path = str(Path(bpy.path.abspath(job.request.image)).resolve())
    img = bpy.data.images.load(path, check_existing=True)
    bg = data.background_images[0] if len(data.background_images) else data.background_images.new()
    bg.image = img
    bg.alpha = 1.0
    bg.display_depth = "BACK"
    bg.frame_method = "FIT"
    f = rig.atlas.fit
    f.has_fit = True
    f.image_path = job.request.image
    f.keypoint_error_px = float(res.keypoint_error_px)
    f.mask_iou = -1.0 if res.mask_iou is None else float(res.mask_iou)
    f.seconds = float(res.seconds)
    f.focal_px = float(res.camera.focal_px)
    f.width, f.height = int(res.camera.width), int(res.camera.height)
    f.camera = cam
    return cam


def use_fit_camera(scene, rig) -> bpy.types.Object:
    """Make the character's fit camera the scene camera and set the render resolution to the photo's."""
    f = rig.atlas.fit
    if not f.has_fit or f.camera is None:
        raise FitImageError(f"'{rig.name}' has no fit camera")
    scene.camera = f.camera
    scene.render.resolution_x, scene.render.resolution_y = f.width, f.height
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    return f.camera
