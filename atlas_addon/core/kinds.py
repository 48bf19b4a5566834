"""Every string vocabulary of the plans and of a character's stored state, in one place.

The plans are plain data, so "what kind of shape key", "who owns a driver" and "which parameter
group" are strings. They are :class:`enum.StrEnum` members here: a member *is* its string
(``KeyKind.SHAPE == "shape"``, hashes alike, prints alike), so plans compare, hash and print exactly
as before and Blender accepts the members wherever it wants an enum identifier, while a typo in code
is an ``AttributeError`` at import instead of a silent mismatch, and a reader finds every value of a
vocabulary (and what it means) in one place.

Values stored in .blend files (:class:`Role`, :class:`CorrectiveTarget`) and the driver-owner tokens
are upper case (Blender enum identifiers); the plan's own kinds are lower case (they also name
parameter groups in ``PARAM_PATHS`` and in the Python API). Never rename a value: saved files and
scripts hold them.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = [
    "IDENTITY_GROUPS",
    "PARAM_GROUPS",
    "CorrectiveTarget",
    "DriverFunction",
    "DriverKind",
    "DriverOwner",
    "KeyKind",
    "ParamGroup",
    "PolygonKind",
    "PosePreset",
    "Role",
    "VariableSource",
]


class KeyKind(StrEnum):
    """What a planned shape key holds (``ShapeKeySpec.kind``)."""

    BASIS = "basis"  # the template surface
    SHAPE = "shape"  # one surface shape component (driven by ``atlas.shape[i]``, through the Key's mirror)
    EXPRESSION = "expression"  # one expression (driven by ``atlas.expression[i]``, through the mirror)
    CORRECTIVE = "corrective"  # the live pose correctives' shape-key sink


class DriverOwner(StrEnum):
    """The datablock a planned driver lives on (``DriverSpec.owner``)."""

    KEY = "KEY"  # the body's Key: shape-key values


class VariableSource(StrEnum):
    """Where a driver variable reads (``VariableSpec.source``)."""

    KEY_DATA = "KEY_DATA"  # custom properties of the body's Key: the parameter mirror (core/identity.py)


class DriverKind(StrEnum):
    """What a planned driver computes (``DriverSpec.kind``). Skeleton latents and skeletal attributes
    are not driven: they are static pose-bone channels (:mod:`atlas_addon.core.identity`)."""

    SHAPE = "shape"
    EXPRESSION = "expression"


class DriverFunction(StrEnum):
    """How a driver's linear combination becomes the channel value (``DriverSpec.function``)."""

    LINEAR = "linear"
    EXP = "exp"  # scales: 2^σ = exp(σ ln 2)


class PolygonKind(StrEnum):
    """Faces of the planned body mesh (``MeshSpec.polygon_kind``)."""

    POLYGONS = "polygons"  # the model's authored polygons (quads)
    TRIANGLES = "triangles"  # the triangulation (models without polygons)


class ParamGroup(StrEnum):
    """Groups of a character's parameters (reset, API, the parameter paths)."""

    SHAPE = "shape"
    EXPRESSION = "expression"
    SKELETON = "skeleton"
    ATTRIBUTES = "attributes"  # direct skeletal attribute offsets
    POSE = "pose"
    TRANSFORM = "transform"  # global rotation and translation


#: every group, in the order the API documents them
PARAM_GROUPS = tuple(ParamGroup)
#: the groups a preset or a random identity sets (resetting one of them un-names the preset)
IDENTITY_GROUPS = (ParamGroup.SHAPE, ParamGroup.SKELETON, ParamGroup.ATTRIBUTES)


class PosePreset(StrEnum):
    """Pose presets computed on the shaped skeleton (:func:`atlas_addon.core.posing.pose_preset`)."""

    REST = "REST"
    A_POSE = "A_POSE"
    T_POSE = "T_POSE"
    DEMO = "DEMO"


class Role(StrEnum):
    """``Object.atlas.role``: what an object is to the add-on (stored in .blend files)."""

    NONE = "NONE"
    RIG = "RIG"  # the armature of a character: holds its parameters
    BODY = "BODY"  # the body mesh of a character
    HELPER = "HELPER"  # the hidden mesh holding a character's live corrective offsets
    STAGE = "STAGE"  # the hidden identity stage: shares the body's mesh, blends its shape keys


class CorrectiveTarget(StrEnum):
    """``Object.atlas.corrective_target``: where the live pose correctives are written (stored)."""

    NODES = "NODES"  # the helper mesh read by the body's Geometry Nodes modifier (fast)
    SHAPE_KEY = "SHAPE_KEY"  # the body's corrective shape key
