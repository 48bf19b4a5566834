"""Workbench preview render of a character: camera framing the full body, studio light, floor shadow.

Used by ``headless/make_human.py``; works with the bpy module and inside Blender (background mode).
"""

from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Vector

__all__ = ["render_png", "setup_preview"]

BACKGROUND = (0.255, 0.258, 0.265)  # linear; ≈ the lit floor seen at the horizon (no visible edge)
FLOOR_COLOR = (0.93, 0.93, 0.94, 1.0)


def _bounds(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return vertices.min(axis=0), vertices.max(axis=0)


def setup_preview(
    scene: bpy.types.Scene,
    vertices: np.ndarray,
    resolution: int = 1024,
    azimuth_deg: float = -28.0,
    elevation_deg: float = 8.0,
    lens_mm: float = 70.0,
    aspect: float = 0.75,
    floor: bool = True,
) -> bpy.types.Object:
    """Camera + Workbench settings framing ``vertices`` (world, (V, 3)); the character faces -Y.

    ``azimuth_deg`` turns the camera around the body (0 = straight in front), ``elevation_deg``
    raises it. The frame is portrait (``aspect`` = width / height), ``resolution`` = height in px.
    """
    lo, hi = _bounds(vertices)
    centre = (lo + hi) / 2.0
    size = hi - lo
    # --- render settings
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_y = int(resolution)
    scene.render.resolution_x = round(resolution * aspect)
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.studio_light = "paint.sl"  # soft, warm studio light (bundled with Blender)
    shading.color_type = "MATERIAL"
    shading.show_shadows = True
    shading.shadow_intensity = 0.5
    shading.show_cavity = True
    shading.cavity_type = "WORLD"
    shading.cavity_ridge_factor = 0.6
    shading.cavity_valley_factor = 0.8
    shading.show_specular_highlight = True
    scene.display.light_direction = (0.25, 0.35, 0.9)  # towards the light: behind, above -> shadow in front
    scene.display.shadow_shift = 0.05
    scene.display.render_aa = "16"
    if scene.world is None:
        scene.world = bpy.data.worlds.new("ATLAS_preview_world")
    scene.world.color = BACKGROUND
    scene.view_settings.view_transform = "Standard"
    # --- floor (receives the Workbench shadow)
    if floor:
        me = bpy.data.meshes.new("ATLAS_preview_floor")
        r = 200.0  # far beyond the camera clip: no visible horizon edge
        z = float(lo[2])
        me.from_pydata([(-r, -r, z), (r, -r, z), (r, r, z), (-r, r, z)], [], [(0, 1, 2, 3)])
        mat = bpy.data.materials.new("ATLAS_preview_floor")
        mat.diffuse_color = FLOOR_COLOR
        me.materials.append(mat)
        fl = bpy.data.objects.new("ATLAS_preview_floor", me)
        fl.location = (float(centre[0]), float(centre[1]), 0.0)
        scene.collection.objects.link(fl)
    # --- camera: perspective, distance so the body height fits with a margin
    cam_data = bpy.data.cameras.new("ATLAS_preview_camera")
    cam_data.lens = lens_mm
    cam_data.sensor_fit = "VERTICAL"
    cam_data.clip_end = 1000.0
    cam = bpy.data.objects.new("ATLAS_preview_camera", cam_data)
    scene.collection.objects.link(cam)
    fov_v = 2.0 * math.atan(cam_data.sensor_height / (2.0 * lens_mm))
    fov_h = 2.0 * math.atan(math.tan(fov_v / 2.0) * aspect)
    half_h = 0.5 * float(size[2]) * 1.10
    half_w = 0.5 * float(max(size[0], size[1])) * 1.10
    dist = max(half_h / math.tan(fov_v / 2.0), half_w / math.tan(fov_h / 2.0)) + 0.5 * float(size[1])
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    direction = Vector((math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)))
    target = Vector((float(centre[0]), float(centre[1]), float(centre[2])))
    cam.location = target + dist * direction
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


def render_png(scene: bpy.types.Scene, path: str) -> None:
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True, scene=scene.name)
