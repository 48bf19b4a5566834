"""Bulk data between numpy and Blender: the only code that knows foreach_get/foreach_set layouts.

* :mod:`.mesh_io`: mesh creation (vertices, polygons, UVs, smooth shading), shape keys, vertex groups,
  evaluated vertices.
* :mod:`.armature_io`: pose rotations, pose-bone matrices, parameter collections.

Everything goes through contiguous float32/int32 buffers; no per-vertex Python loops.
"""
