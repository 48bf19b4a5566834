"""Slider ranges of the character parameters (hard and soft), shared by the plan and the Blender layer.

Hard ranges of the parameters equal the shape-key slider ranges, so a driver output is never clamped
by Blender (a shape key's value is clamped to ``[slider_min, slider_max]``, at most ±10);
``props.py`` gives the PropertyGroups the same ranges and ``character.set_params`` clamps to them
(with a warning) so what is stored is what the body shows. Soft ranges are where the sliders drag.
"""

from __future__ import annotations

__all__ = [
    "ATTRIBUTE_RANGE",
    "ATTRIBUTE_SOFT_RANGE",
    "EXPRESSION_RANGE",
    "LATENT_RANGE",
    "LATENT_SOFT_RANGE",
    "SHAPE_RANGE",
    "SHAPE_SOFT_RANGE",
]

SHAPE_RANGE = (-10.0, 10.0)  # unit-variance surface coefficients
SHAPE_SOFT_RANGE = (-5.0, 5.0)
EXPRESSION_RANGE = (-1.0, 2.0)  # 0 = neutral, 1 = full; a little over- and undershoot for animators
LATENT_RANGE = (-20.0, 20.0)  # unit-variance skeleton latents
LATENT_SOFT_RANGE = (-5.0, 5.0)
ATTRIBUTE_RANGE = (-5.0, 5.0)  # direct skeletal attribute offsets (length fractions / log2 scales)
ATTRIBUTE_SOFT_RANGE = (-1.0, 1.0)
