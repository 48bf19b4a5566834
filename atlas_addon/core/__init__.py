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
    FileReadError,
    IndexRangeError,
    MetadataError,
    MissingKeyError,
    ModelFormatError,
    NonFiniteError,
    NotAZipError,
    NpyHeaderError,
    ParamsError,
    PickledDataError,
    ShapeMismatchError,
    SizeLimitError,
    TopologyError,
    UnexpectedKeyError,
    UnsupportedArchiveError,
    ValueRangeError,
    WeightSumError,
)
from .model import Model, Output, default_model_path, load_model
from .params import Params

__all__ = [
    "AtlasError",
    "AtlasModelError",
    "DTypeMismatchError",
    "DefaultModelMissingError",
    "FileReadError",
    "IndexRangeError",
    "MetadataError",
    "MissingKeyError",
    "Model",
    "ModelFormatError",
    "NonFiniteError",
    "NotAZipError",
    "NpyHeaderError",
    "Output",
    "Params",
    "ParamsError",
    "PickledDataError",
    "ShapeMismatchError",
    "SizeLimitError",
    "TopologyError",
    "UnexpectedKeyError",
    "UnsupportedArchiveError",
    "ValueRangeError",
    "WeightSumError",
    "default_model_path",
    "load_model",
]
