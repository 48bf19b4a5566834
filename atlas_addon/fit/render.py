"""Masks and triangle ids of a body, rendered by Blender through an offscreen scene.

The fitter's renderer callback (``core.fitting.Renderer``): vertices + camera in, per-pixel
triangle ids out (−1 = background). A private scene ``ATLAS_fit_render`` holds a triangle mesh
with the model's faces (polygon i = triangle i, id i+1 in a byte colour) and a camera; it renders
with Workbench (flat light, vertex colours, no AA, Standard view transform: the colour bytes come
out exactly) at the image's resolution with transparent film (alpha = coverage). The user's scenes,
render settings, selection and active objects are never touched; :meth:`MaskRenderer.close`
removes every datablock it made (use it as a context manager).

Measured (2 shared cores, 512², 27.5k triangles): ≈ 50–90 ms per render incl. the PNG round trip.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile

import bpy
import numpy as np

from ..bridge import fit_io
from ..core.fitting.camera import SENSOR_MM, Camera

__all__ = ["MaskRenderer", "apply_camera"]

SCENE_NAME = "ATLAS_fit_render"


def apply_camera(cam_obj: bpy.types.Object, camera: Camera) -> None:
    """Make a Blender camera object equal to a fitting :class:`Camera` (see core.fitting.camera)."""
    data = cam_obj.data
    data.type = "PERSP"
    data.sensor_fit = "AUTO"
    data.sensor_width = SENSOR_MM
    data.lens = camera.focal_px * SENSOR_MM / max(camera.width, camera.height)
    data.shift_x = data.shift_y = 0.0
    data.clip_start = 0.01
    data.clip_end = 1000.0
    from mathutils import Matrix

    cam_obj.matrix_world = Matrix([list(map(float, row)) for row in camera.matrix_world])


@contextlib.contextmanager
def _quiet():
    """Silence Blender's per-render "Fra: … Saved …" lines on stdout in background mode (a fit
    renders a dozen times); the UI has no console to spare either way."""
    if not bpy.app.background:
        yield
        return
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # a captured/replaced stdout: nothing to silence
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


class MaskRenderer:
    """Callable ``(vertices, camera) -> ids`` backed by a private Workbench scene."""

    def __init__(self, model, width: int, height: int):
        self.width, self.height = int(width), int(height)
        self.model = model
        self._tmp = tempfile.mkdtemp(prefix="atlas_fit_")
        self._path = os.path.join(self._tmp, "ids.png")
        sc = bpy.data.scenes.new(SCENE_NAME)
        self.scene = sc
        self.mesh = fit_io.create_id_mesh("ATLAS_fit_render_mesh", model.template, model.faces)
        self.obj = bpy.data.objects.new("ATLAS_fit_render_body", self.mesh)
        sc.collection.objects.link(self.obj)
        self.cam_data = bpy.data.cameras.new("ATLAS_fit_render_camera")
        self.cam = bpy.data.objects.new("ATLAS_fit_render_camera", self.cam_data)
        sc.collection.objects.link(self.cam)
        sc.camera = self.cam
        r = sc.render
        r.engine = "BLENDER_WORKBENCH"
        r.resolution_x, r.resolution_y, r.resolution_percentage = self.width, self.height, 100
        r.pixel_aspect_x = r.pixel_aspect_y = 1.0
        r.film_transparent = True
        r.dither_intensity = 0.0
        r.use_border = False
        r.filepath = self._path
        s = r.image_settings
        s.file_format = "PNG"
        s.color_mode = "RGBA"
        s.color_depth = "8"
        s.compression = 0
        sc.view_settings.view_transform = "Standard"
        sc.view_settings.look = "None"
        sc.view_settings.exposure = 0.0
        sc.view_settings.gamma = 1.0
        sc.display.render_aa = "OFF"
        sh = sc.display.shading
        sh.light = "FLAT"
        try:
            sh.color_type = "VERTEX"
        except TypeError:  # pragma: no cover - older/newer enum names
            sh.color_type = "ATTRIBUTE"
        for flag in ("show_object_outline", "show_cavity", "show_shadows", "show_specular_highlight", "show_xray"):
            if hasattr(sh, flag):
                setattr(sh, flag, False)
        sc.display_settings.display_device = sc.display_settings.display_device  # keep default (sRGB)
        self.renders = 0

    def __enter__(self) -> MaskRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __call__(self, vertices: np.ndarray, camera: Camera) -> np.ndarray:
        fit_io.write_vertices(self.mesh, vertices)
        apply_camera(self.cam, camera)
        with _quiet():
            bpy.ops.render.render(write_still=True, scene=self.scene.name)
        img = bpy.data.images.load(self._path, check_existing=False)
        try:
            img.colorspace_settings.name = "Non-Color"
            px = fit_io.image_pixels(img)
        finally:
            bpy.data.images.remove(img)
        self.renders += 1
        b = np.rint(px[..., :3] * 255.0).astype(np.int64)
        ids = b[..., 0] | (b[..., 1] << 8) | (b[..., 2] << 16)
        ids = ids - 1
        ids[(px[..., 3] < 0.5) | (ids >= self.model.faces.shape[0])] = -1
        return ids.astype(np.int32)

    def close(self) -> None:
        for coll, item in (
            (bpy.data.objects, "obj"),
            (bpy.data.objects, "cam"),
            (bpy.data.meshes, "mesh"),
            (bpy.data.cameras, "cam_data"),
            (bpy.data.scenes, "scene"),
        ):
            ob = getattr(self, item, None)
            if ob is not None:
                with contextlib.suppress(ReferenceError):
                    coll.remove(ob)
                setattr(self, item, None)
        try:
            if os.path.exists(self._path):
                os.remove(self._path)
            os.rmdir(self._tmp)
        except OSError:
            pass
