"""bpy-free core of the ATLAS add-on: model format, kinematics, skinning, correctives.

Imports only the standard library and numpy. Public API (docs/api.md)::

    from atlas_addon.core import load_model, Params
    model = load_model()              # the built-in default body
    out = model.forward(Params(shape=[1.0], pose=...))
    out.vertices, out.joint_matrices, out.keypoints
"""

from .errors import (
    AtlasError,
    AtlasModelError,
    DefaultModelMissingError,
    DTypeMismatchError,
    IndexRangeError,
    MetadataError,
    MissingKeyError,
    ModelFormatError,
    NonFiniteError,
    NotAZipError,
    ParamsError,
    PickledDataError,
    ShapeMismatchError,
    TopologyError,
    UnexpectedKeyError,
    WeightSumError,
)
from .model import Model, Output, default_model_path, load_model
from .params import Params

__all__ = [
    "AtlasError",
    "AtlasModelError",
    "DTypeMismatchError",
    "DefaultModelMissingError",
    "IndexRangeError",
    "MetadataError",
    "MissingKeyError",
    "Model",
    "ModelFormatError",
    "NonFiniteError",
    "NotAZipError",
    "Output",
    "Params",
    "ParamsError",
    "PickledDataError",
    "ShapeMismatchError",
    "TopologyError",
    "UnexpectedKeyError",
    "WeightSumError",
    "default_model_path",
    "load_model",
]
