"""Animation in: BVH retargeting onto a character (:mod:`.bvh`) and ATLAS parameter sequences
(:mod:`.sequence`). The maths and file formats are bpy-free in ``core/retarget.py``,
``core/bvh.py`` and ``core/sequence.py``; this package only talks to Blender."""
