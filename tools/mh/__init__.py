"""Build-time helpers for the built-in default body (MakeHuman CC0 data read from the ``anny`` wheel).

numpy + stdlib only (no torch, no anny import). Modules:

* :mod:`tools.mh.wheel`    -- read members of the wheel zip: OBJ, targets, rigs, weights, face units,
  torch ``.pth`` files (torch-free), with the MakeHuman -> Blender axis conversion.
* :mod:`tools.mh.macros`   -- MPFB2 macro-slider target combination and body sampling.
* :mod:`tools.mh.skeleton` -- the 77-joint skeleton, rest frames, skeletal attributes, limits.
* :mod:`tools.mh.fitting`  -- attribute fitting, exact LBS inversion, PCA.
"""
