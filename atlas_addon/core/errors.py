"""Typed errors raised by the ATLAS core.

Every error that a model file can provoke derives from :class:`ModelFormatError`
and names the offending key, so operators can report it verbatim.
"""

from __future__ import annotations


class AtlasError(Exception):
    """Base class of every error raised deliberately by the ATLAS add-on."""


class AtlasModelError(AtlasError):
    """A model could not be loaded or used."""


class DefaultModelMissingError(AtlasModelError):
    """The built-in default model file is not present in this installation."""


class ModelFormatError(AtlasModelError):
    """A model file violates the format (see docs/model_format.md).

    Attributes
    ----------
    key : str
        The npz key (or ``"<file>"`` / ``"metadata.<field>"``) that is wrong.
    problem : str
        Human readable description of the problem.
    """

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class FileReadError(ModelFormatError):
    """The model file cannot be opened: it does not exist, is a directory, is unreadable, or its
    path cannot be resolved (a symlink loop)."""


class NotAZipError(ModelFormatError):
    """The file is not a zip archive (an .npz file is a zip of .npy members), or its zip structure
    is corrupt (end record, directory, local headers, offsets, truncated or corrupt data, CRC)."""


class UnsupportedArchiveError(ModelFormatError):
    """A sound zip archive that uses what the format does not allow: a compression method other
    than stored or deflate (e.g. LZMA, bzip2), encryption, several disks."""


class NpyHeaderError(ModelFormatError):
    """A member's ``.npy`` header is malformed or disagrees with the member's size."""


class SizeLimitError(ModelFormatError):
    """Declared sizes exceed the format's bounds (a dimension, the metadata, the whole archive, or
    how much the archive inflates): refused before anything large is decompressed."""


class PickledDataError(ModelFormatError):
    """A member holds a pickled (object) array; such files are refused, never unpickled."""


class MissingKeyError(ModelFormatError):
    """A required key (or a key required by a present optional block) is absent."""


class UnexpectedKeyError(ModelFormatError):
    """A key that the format does not define is present."""


class ShapeMismatchError(ModelFormatError):
    """An array has the wrong number of dimensions or a size inconsistent with other arrays."""


class DTypeMismatchError(ModelFormatError):
    """An array has a dtype the format does not allow for that key."""


class NonFiniteError(ModelFormatError):
    """An array contains NaN or Inf."""


class TopologyError(ModelFormatError):
    """Joint parents are not topologically ordered (a parent must precede its children)."""


class IndexRangeError(ModelFormatError):
    """An index array refers outside its target range."""


class WeightSumError(ModelFormatError):
    """Skin weights (or regressor weights) do not sum to one / are negative."""


class ValueRangeError(ModelFormatError):
    """Finite values outside the plausible bounds of their key (docs/model_format.md §6.2), or a
    covariance that is not positive semi-definite: files that would load but cannot work."""


class MetadataError(ModelFormatError):
    """The JSON metadata entry is missing, unparsable or inconsistent with the arrays."""


class ParamsError(AtlasError):
    """A :class:`~atlas_addon.core.params.Params` value is malformed or does not fit the model.

    Attributes
    ----------
    field : str or None
        The parameter field that is wrong (``"pose"``, ``"shape"``, ...), when one is to blame.
    """

    def __init__(self, message: str, field: str | None = None):
        self.field = field
        super().__init__(message)


# ---------------------------------------------------------------------- animation in (docs/animation.md)
class MotionError(AtlasError):
    """Motion data (a BVH file, a parameter sequence) could not be read or applied."""


class BvhFormatError(MotionError):
    """A BVH file is empty, corrupt or truncated. ``line`` is the 1-based line of the problem (0 = whole file)."""

    def __init__(self, path: str, problem: str, line: int = 0):
        self.path = path
        self.problem = problem
        self.line = line
        where = f" (line {line})" if line else ""
        super().__init__(f"{path}{where}: {problem}")


class BvhMappingError(MotionError):
    """The joints of a BVH file do not map onto the character. ``unknown`` lists the BVH joint names
    that no map entry matched."""

    def __init__(self, message: str, unknown: list[str] | None = None):
        self.unknown = list(unknown or [])
        super().__init__(message)


class JointMapError(MotionError):
    """A joint-name map (built-in name or user JSON file) is invalid."""


class SequenceFormatError(MotionError):
    """A parameter-sequence file violates the format (docs/animation.md). ``key`` names the field."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}: {problem}")


class SequenceModelMismatchError(SequenceFormatError):
    """A parameter sequence was written for another model (fingerprint or sizes differ)."""


class OutputError(AtlasError):
    """An output file or folder cannot be written."""


# ---------------------------------------------------------------------- single-image fitting (issue 12)
# Every bad fitting input raises a FitError subclass whose message names the problem; callers
# (operators, headless, api.fit_image) report it and leave the scene unchanged.


class FitError(AtlasError):
    """A single-image fit could not run on these inputs."""


class FitImageError(FitError):
    """The photo is missing, unreadable or empty."""


class FitMaskError(FitError):
    """The mask is missing, unreadable, empty, or does not have the photo's size."""


class KeypointFileError(FitError):
    """A keypoints file is missing, not JSON, or not in a known layout."""


class KeypointCountError(KeypointFileError):
    """A keypoint list has the wrong number of entries for its format."""


class NoVisibleKeypointsError(FitError):
    """No keypoint is visible (all confidence flags are zero)."""


class DegenerateKeypointsError(FitError):
    """The visible keypoints are all on one spot (or too few to place a body)."""


class PersonTooSmallError(FitError):
    """The person is smaller than the fitter can work with (< 64 px tall)."""


class FocalLengthError(FitError):
    """The focal length is NaN, infinite or not positive."""


class DetectorUnavailableError(FitError):
    """No keypoints were given and the optional detector (mediapipe) is not installed."""


class DetectionFailedError(FitError):
    """The detector found no person in the photo."""
