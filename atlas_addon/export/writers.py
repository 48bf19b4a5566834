"""Format writers: Blender's own exporters run on the export copy with a preset's settings, plus a
USD post-process for what Blender 5.0's USD exporter does not write.

The exporters run with the copy's private scene as context (``temp_override``), so nothing of the
user's scene (selection, visibility, frame, other objects) takes part. Settings come from the
preset data in :mod:`atlas_addon.core.export_plan` (every option that matters is explicit).
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..core import export_plan as ep
from ..log import get_logger

log = get_logger(__name__)

__all__ = ["postprocess_usd", "write"]

_OPERATORS = {
    "FBX": ("export_scene", "fbx"),
    "GLTF": ("export_scene", "gltf"),
    "USD": ("wm", "usd_export"),
}


def write(context, copy, path: Path, settings: ep.ExportSettings) -> None:
    """Write ``copy`` to ``path`` with the format's exporter; raises :class:`ExportError` on failure."""
    module, name = _OPERATORS[settings.format]
    op = getattr(getattr(bpy.ops, module), name)
    kwargs = _supported(op, settings.format, settings.exporter_kwargs(path.suffix.lower()))
    scene = copy.scene
    scene.frame_set(scene.frame_start)
    view_layer = copy.view_layer
    with context.temp_override(
        scene=scene,
        view_layer=view_layer,
        active_object=copy.rig,
        object=copy.rig,
        selected_objects=[copy.rig, copy.body],
        selected_editable_objects=[copy.rig, copy.body],
    ):
        view_layer.objects.active = copy.rig
        try:
            result = op(filepath=str(path), **kwargs)
        except RuntimeError as exc:  # bpy.ops turns the exporter's error report into RuntimeError
            raise ep.ExportError(f"Blender's {settings.format} exporter failed: {exc}") from None
    if "FINISHED" not in result:
        raise ep.ExportError(f"Blender's {settings.format} exporter did not finish ({', '.join(result)})")


def _supported(op, fmt: str, kwargs: dict) -> dict:
    """The preset's options this Blender's exporter knows. Presets name every option that matters on
    the newest Blender; older exporters lack some (Blender 4.2's USD exporter has no ``export_points``,
    ``convert_scene_units``, ...). Those are dropped with a log line: the file is then what that
    exporter writes by default for them, which the tests check on every supported version."""
    known = {p.identifier for p in op.get_rna_type().properties}
    dropped = sorted(k for k in kwargs if k not in known)
    if dropped:
        log.info(
            "Blender %s's %s exporter has no option(s) %s: left at its defaults",
            bpy.app.version_string,
            fmt,
            ", ".join(dropped),
        )
    return {k: v for k, v in kwargs.items() if k in known}


def postprocess_usd(path: Path, plan: ep.ExportPlan) -> list[str]:
    """Lean, complete USD: sparse blend shapes and a static pose at the default time.

    Blender 5.0 writes every blend shape with an offset for every point (our targets are sparse);
    and a static export's pose and blend-shape weights only as a time sample, which readers that
    evaluate the default time (no animation) do not apply. Uses the ``pxr`` module (bundled with
    Blender; ``usd-core`` in the development environment). Returns warnings."""
    try:
        from pxr import Usd, UsdSkel, Vt
    except ImportError:  # pragma: no cover - Blender ships pxr
        return ["the USD file keeps Blender's dense blend shapes (no pxr module to post-process it)"]
    stage = Usd.Stage.Open(str(path))
    for prim in stage.Traverse():
        if prim.IsA(UsdSkel.BlendShape):
            bs = UsdSkel.BlendShape(prim)
            offsets = np.asarray(bs.GetOffsetsAttr().Get(), dtype=np.float32)
            idx_attr = bs.GetPointIndicesAttr()
            idx = idx_attr.Get()
            idx = np.arange(offsets.shape[0]) if idx is None else np.asarray(idx)
            keep = np.nonzero(np.any(offsets != 0.0, axis=1))[0]
            if keep.size == 0:  # a shape without offsets still needs one entry to be valid
                keep = np.array([0])
            bs.GetOffsetsAttr().Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(offsets[keep])))
            idx_attr.Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(idx[keep], dtype=np.int32)))
            normals = bs.GetNormalOffsetsAttr()
            if normals.HasAuthoredValue():
                n = np.asarray(normals.Get(), dtype=np.float32)
                if n.shape[0] == offsets.shape[0]:
                    normals.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(n[keep])))
        if not plan.animated and prim.IsA(UsdSkel.Animation):
            anim = UsdSkel.Animation(prim)
            for attr in (
                anim.GetTranslationsAttr(),
                anim.GetRotationsAttr(),
                anim.GetScalesAttr(),
                anim.GetBlendShapeWeightsAttr(),
            ):
                times = attr.GetTimeSamples()
                if times:
                    attr.Set(attr.Get(times[0]))  # the same values at the default time
    # Save() appends to a crate (.usdc) file and leaves the replaced data in it: export a fresh copy
    fresh = path.with_name(f".compact_{path.name}")
    stage.GetRootLayer().Export(str(fresh))
    del stage
    fresh.replace(path)
    return []
