"""ATLAS parameter sequences: per-frame :class:`~atlas_addon.core.params.Params` as a file
(``.npz`` or ``.json``; format reference in docs/animation.md).

A sequence is the exchange format for motion expressed in the model's own parameters: keyframes of a
character written out, fits of a video read in, batches of bodies. Every field of ``Params`` is
either **animated** (one row per frame: ``(F, n)``, pose ``(F, J, 3)``) or **constant** (one row for
the whole sequence: ``(n,)``, pose ``(J, 3)``), or absent (the character keeps its own value, e.g. a
motion without identity). Values are **float32**, the precision Blender stores keyframes in, so a
sequence written from a character and read back onto it is exact (file -> keyframes -> file gives the
same numbers). A sequence names the model it was made for by the model's rig fingerprint
(:func:`~atlas_addon.core.rigplan.rig_fingerprint`) and its joint names; reading it onto another
model is refused unless asked for.

Reading never unpickles, checks sizes before decompressing and every value for finiteness.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import archive
from . import model_format as fmt
from .atomic import replacing
from .errors import ModelFormatError, SequenceFormatError, SequenceModelMismatchError
from .params import Params
from .rigplan import rig_fingerprint

__all__ = ["FIELDS", "MAX_JSON_BYTES", "SEQUENCE_FORMAT", "ParamsSequence", "float32_text"]

SEQUENCE_FORMAT = "atlas-params-sequence"
SEQUENCE_VERSION = 1
FIELDS = tuple(f.name for f in fields(Params))  # shape, expression, skeleton, skeletal_attributes, pose, ...
IDENTITY_FIELDS = ("shape", "skeleton", "skeletal_attributes")
MAX_FILE_BYTES = 1 << 30  # 1 GiB: ~1.3 M frames of a 77-joint pose
# JSON is parsed into Python objects first: ~35 bytes of memory per byte of file (a 22 MB file took 770 MB), so a
# 1 GiB JSON needed ~35 GB. 64 MiB (~24,000 frames of a 77-joint pose) stays near 2 GB; longer sequences use .npz.
MAX_JSON_BYTES = 64 << 20
MAX_FRAMES = 10_000_000
MIN_FPS, MAX_FPS = 1e-3, 1e6  # frame rates a sequence can be played at (a "1e300 fps" file is a broken file)


def _row_ndim(name: str) -> int:
    """Dimensions of one frame's value of a field (pose is (J, 3), the others vectors)."""
    return 2 if name == "pose" else 1


def model_sizes(model) -> dict[str, tuple[int, ...]]:
    return {
        "shape": (model.num_shape,),
        "expression": (model.num_expression,),
        "skeleton": (model.num_skeleton,),
        "skeletal_attributes": (model.num_attributes,),
        "pose": (model.num_joints, 3),
        "global_rotation": (3,),
        "global_translation": (3,),
    }


def float32_text(values: np.ndarray) -> str:
    """JSON text of a float32 array with the shortest decimals that read back to the same float32."""
    a = np.asarray(values, dtype=np.float32)
    if a.ndim == 0:
        return _f32(a)
    return "[" + ",".join(float32_text(x) for x in a) + "]"


def _f32(x) -> str:
    s = str(np.float32(x))  # numpy prints the shortest round-trip repr of a float32
    if s in ("nan", "inf", "-inf"):
        raise SequenceFormatError("<value>", "non-finite values cannot be written")
    return s


@dataclass
class ParamsSequence:
    """Per-frame parameters of one character (see the module docstring)."""

    num_frames: int
    fps: float = 30.0
    frame_start: int = 1
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    model_name: str = ""
    model_fingerprint: str = ""
    joint_names: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)  # free JSON: provenance, notes

    def __post_init__(self) -> None:
        self.fields = {k: np.asarray(v, dtype=np.float32) for k, v in self.fields.items()}
        self.validate()

    # ------------------------------------------------------------------ structure
    def validate(self) -> None:
        bad = isinstance(self.num_frames, bool) or not isinstance(self.num_frames, int | np.integer)
        if bad or not 1 <= int(self.num_frames) <= MAX_FRAMES:
            raise SequenceFormatError("num_frames", f"must be an integer in 1..{MAX_FRAMES}, got {self.num_frames!r}")
        self.num_frames = int(self.num_frames)
        if isinstance(self.fps, bool) or not isinstance(self.fps, int | float) or not math.isfinite(self.fps):
            raise SequenceFormatError("fps", f"must be a positive number, got {self.fps!r}")
        if not MIN_FPS <= self.fps <= MAX_FPS:
            raise SequenceFormatError("fps", f"must be between {MIN_FPS:g} and {MAX_FPS:g}, got {self.fps!r}")
        self.fps = float(self.fps)
        if isinstance(self.frame_start, bool) or not isinstance(self.frame_start, int | np.integer):
            raise SequenceFormatError("frame_start", f"must be an integer, got {self.frame_start!r}")
        self.frame_start = int(self.frame_start)
        unknown = set(self.fields) - set(FIELDS)
        if unknown:
            raise SequenceFormatError(sorted(unknown)[0], f"unknown field (fields: {', '.join(FIELDS)})")
        if not self.fields:
            raise SequenceFormatError("fields", "a sequence needs at least one field")
        for name, a in self.fields.items():
            nd = _row_ndim(name)
            if a.ndim not in (nd, nd + 1):
                raise SequenceFormatError(
                    name, f"must have {nd} (constant) or {nd + 1} (per frame) dimensions, got {a.shape}"
                )
            if a.ndim == nd + 1 and a.shape[0] != self.num_frames:
                raise SequenceFormatError(name, f"has {a.shape[0]} frames, the sequence has {self.num_frames}")
            if name == "pose" and a.shape[-1] != 3:
                raise SequenceFormatError(name, f"must end in 3 Euler angles per joint, got {a.shape}")
            if name in ("global_rotation", "global_translation") and a.shape[-1] != 3:
                raise SequenceFormatError(name, f"must have 3 entries per frame, got {a.shape}")
            if not np.isfinite(a).all():
                raise SequenceFormatError(name, "contains NaN or Inf")

    def is_animated(self, name: str) -> bool:
        return name in self.fields and self.fields[name].ndim == _row_ndim(name) + 1

    @property
    def frame_end(self) -> int:
        return self.frame_start + self.num_frames - 1

    @property
    def has_identity(self) -> bool:
        return any(k in self.fields for k in IDENTITY_FIELDS)

    def value(self, name: str, index: int) -> np.ndarray | None:
        """float32 value of a field at frame ``index`` (0-based), or None if the field is absent."""
        a = self.fields.get(name)
        if a is None:
            return None
        return a[index] if self.is_animated(name) else a

    def frame(self, index: int, base: Params | None = None) -> Params:
        """Params of frame ``index`` (0-based); absent fields come from ``base`` (default zeros)."""
        if not 0 <= index < self.num_frames:
            raise IndexError(f"frame {index} outside 0..{self.num_frames - 1}")
        p = (base or Params()).copy()
        for name in self.fields:
            setattr(p, name, np.asarray(self.value(name, index), dtype=np.float64).copy())
        return p

    # ------------------------------------------------------------------ models
    def check_model(self, model, allow_other_model: bool = False) -> None:
        """Raise :class:`SequenceModelMismatchError` unless the sequence fits ``model``: same
        fingerprint (unless ``allow_other_model``) and exactly the model's sizes for every field."""
        fp = rig_fingerprint(model)
        if self.model_fingerprint and self.model_fingerprint != fp and not allow_other_model:
            raise SequenceModelMismatchError(
                "model.fingerprint",
                f"the sequence was written for model '{self.model_name or '?'}' ({self.model_fingerprint}), "
                f"not for '{model.name}' ({fp}); pass allow_other_model=True if the models are compatible",
            )
        if self.joint_names and len(self.joint_names) != model.num_joints:
            raise SequenceModelMismatchError(
                "model.joint_names",
                f"the sequence has {len(self.joint_names)} joints, model '{model.name}' has {model.num_joints}",
            )
        if self.joint_names and list(self.joint_names) != list(model.joint_names):
            diff = [a for a, b in zip(self.joint_names, model.joint_names) if a != b][:5]
            raise SequenceModelMismatchError(
                "model.joint_names", f"joint names differ from the model's ({', '.join(diff)} ...)"
            )
        sizes = model_sizes(model)
        for name, a in self.fields.items():
            row = a.shape[1:] if self.is_animated(name) else a.shape
            if tuple(row) != sizes[name]:
                what = "joints" if name == "pose" else "entries"
                got = row[0] if row else 0
                raise SequenceModelMismatchError(
                    name, f"has {got} {what} per frame, model '{model.name}' has {sizes[name][0]}"
                )

    @classmethod
    def from_frames(
        cls,
        frames: list[Params],
        model,
        fps: float,
        frame_start: int = 1,
        include: tuple[str, ...] = FIELDS,
        extra: dict | None = None,
    ) -> ParamsSequence:
        """A sequence of full-size per-frame parameters; fields equal on every frame are stored once."""
        if not frames:
            raise SequenceFormatError("num_frames", "no frames")
        resolved = [f.resolved(model) for f in frames]
        data: dict[str, np.ndarray] = {}
        for name in include:
            stack = np.stack([np.asarray(getattr(p, name), dtype=np.float32) for p in resolved])
            data[name] = stack[0].copy() if (stack == stack[0]).all() else stack
        return cls(
            num_frames=len(frames),
            fps=float(fps),
            frame_start=int(frame_start),
            fields=data,
            model_name=model.name,
            model_fingerprint=rig_fingerprint(model),
            joint_names=list(model.joint_names),
            extra=dict(extra or {}),
        )

    # ------------------------------------------------------------------ files
    def _header(self) -> dict[str, Any]:
        return {
            "format": SEQUENCE_FORMAT,
            "version": SEQUENCE_VERSION,
            "fps": self.fps,
            "frame_start": self.frame_start,
            "num_frames": self.num_frames,
            "model": {"name": self.model_name, "fingerprint": self.model_fingerprint, "joint_names": self.joint_names},
            "animated": sorted(k for k in self.fields if self.is_animated(k)),
            "extra": self.extra,
        }

    def save(self, path: str | Path) -> Path:
        """Write ``.npz`` or ``.json`` (by suffix) atomically (a temporary file renamed into place)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".json"):
            raise SequenceFormatError("<file>", f"unknown sequence file type {path.suffix!r} (use .npz or .json)")
        with replacing(path) as tmp:
            if suffix == ".json":
                head = self._header()
                parts = [json.dumps(head, indent=1)[:-2], ',\n "fields": {']
                items = []
                for name in FIELDS:
                    if name in self.fields:
                        items.append(f'\n  "{name}": {float32_text(self.fields[name])}')
                parts.append(",".join(items) + "\n }\n}\n")
                tmp.write_text("".join(parts), encoding="utf-8")
            else:
                with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                    members = {"metadata": np.array(json.dumps(self._header(), sort_keys=True))}
                    members.update({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in self.fields.items()})
                    for key in sorted(members):
                        buf = io.BytesIO()
                        np.save(buf, members[key], allow_pickle=False)
                        info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                        info.compress_type = zipfile.ZIP_DEFLATED
                        zf.writestr(info, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str | Path) -> ParamsSequence:
        path = Path(path)
        if not path.is_file():
            raise SequenceFormatError("<file>", f"no such file: {path}")
        size = path.stat().st_size
        if size == 0:
            raise SequenceFormatError("<file>", f"{path.name} is empty")
        if size > MAX_FILE_BYTES:
            raise SequenceFormatError("<file>", f"{path.name} is larger than {MAX_FILE_BYTES >> 20} MiB")
        if path.suffix.lower() == ".json":
            if size > MAX_JSON_BYTES:
                raise SequenceFormatError(
                    "<file>", f"{path.name} is larger than {MAX_JSON_BYTES >> 20} MiB: write long sequences as .npz"
                )
            return cls._load_json(path)
        return cls._load_npz(path)

    @classmethod
    def _from_header(cls, head: Any, data: dict[str, np.ndarray]) -> ParamsSequence:
        if not isinstance(head, dict):
            raise SequenceFormatError("<file>", "the header must be a JSON object")
        if head.get("format") != SEQUENCE_FORMAT:
            raise SequenceFormatError("format", f"is {head.get('format')!r}, expected {SEQUENCE_FORMAT!r}")
        if isinstance(head.get("version"), bool) or head.get("version") != SEQUENCE_VERSION:
            raise SequenceFormatError("version", f"{head.get('version')!r} is not supported ({SEQUENCE_VERSION})")
        model = head.get("model", {})
        if not isinstance(model, dict):
            raise SequenceFormatError("model", "must be an object")
        names = model.get("joint_names", [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise SequenceFormatError("model.joint_names", "must be a list of strings")
        extra = head.get("extra", {})
        if not isinstance(extra, dict):
            raise SequenceFormatError("extra", "must be an object")
        for key in ("num_frames", "fps", "frame_start"):
            if key not in head:
                raise SequenceFormatError(key, "is missing")
        seq = cls(
            num_frames=head["num_frames"],
            fps=head["fps"],
            frame_start=head["frame_start"],
            fields=data,
            model_name=str(model.get("name", "")),
            model_fingerprint=str(model.get("fingerprint", "")),
            joint_names=list(names),
            extra=extra,
        )
        declared = head.get("animated")
        if declared is not None and sorted(declared) != sorted(k for k in seq.fields if seq.is_animated(k)):
            raise SequenceFormatError("animated", f"lists {declared} but the per-frame fields differ")
        return seq

    @classmethod
    def _load_json(cls, path: Path) -> ParamsSequence:
        try:
            head = json.loads(path.read_text(encoding="utf-8"))
        except RecursionError:  # 100,000 nested brackets: the stdlib decoder recurses once per level
            raise SequenceFormatError("<file>", f"{path.name} is nested too deeply to be a sequence") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise SequenceFormatError("<file>", f"{path.name} is not valid JSON ({exc})") from None
        if not isinstance(head, dict):
            raise SequenceFormatError("<file>", "the JSON must be an object")
        raw = head.pop("fields", None)
        if not isinstance(raw, dict):
            raise SequenceFormatError("fields", "is missing or not an object")
        data = {}
        for name, v in raw.items():
            if name not in FIELDS:
                raise SequenceFormatError(name, f"unknown field (fields: {', '.join(FIELDS)})")
            try:
                a = np.array(v)
                if a.dtype.kind not in "fiu":  # strings, booleans, objects (ragged lists)
                    raise ValueError
                a = a.astype(np.float64)
            except (ValueError, TypeError, OverflowError):
                raise SequenceFormatError(name, "is not a rectangular array of numbers") from None
            data[name] = a.astype(np.float32)
        return cls._from_header(head, data)

    @classmethod
    def _load_npz(cls, path: Path) -> ParamsSequence:
        """Through the model format's strict archive reader (``core/archive.py``): the container,
        member names, declared sizes and ``.npy`` headers are checked before anything is inflated."""
        arrays: dict[str, np.ndarray] = {}
        try:
            with open(path, "rb") as fh:
                members = archive.read_directory(fh, os.fstat(fh.fileno()).st_size)
                total = sum(m.size for m in members)
                if total > 4 * MAX_FILE_BYTES:
                    raise SequenceFormatError("<file>", f"declares {total >> 20} MiB inflated, refused")
                for m in members:
                    key = m.key
                    if not m.name.endswith(".npy") or "/" in m.name or (key != "metadata" and key not in FIELDS):
                        raise SequenceFormatError(key, f"unknown field (fields: {', '.join(FIELDS)})")
                    if key in arrays:
                        raise SequenceFormatError(key, "appears twice in the archive")
                    header = fmt.read_npy_header(archive.MemberStream(fh, m))
                    if key == "metadata" and (header.dtype.kind != "U" or header.shape != ()):
                        raise SequenceFormatError("metadata", "must be a 0-d string holding JSON")
                    if key != "metadata" and header.dtype.kind not in "fiu":
                        raise SequenceFormatError(key, f"dtype {header.dtype} is not numeric")
                    stream = archive.MemberStream(fh, m)
                    stream.read(header.offset)
                    buf = bytearray(m.size - header.offset)
                    stream.read_into(memoryview(buf))
                    stream.finish()
                    arr = np.frombuffer(buf, dtype=header.dtype, count=math.prod(header.shape))
                    arrays[key] = arr.reshape(header.shape, order="F" if header.fortran_order else "C")
        except ModelFormatError as exc:  # the archive / .npy layer names the member (its words are the model's)
            raise SequenceFormatError(exc.key, exc.problem.replace("model file", "sequence file")) from None
        except OSError as exc:
            raise SequenceFormatError("<file>", f"cannot read {path.name} ({exc.strerror or exc})") from None
        meta = arrays.pop("metadata", None)
        if meta is None:
            raise SequenceFormatError("metadata", "missing, or not a 0-d string holding JSON")
        try:
            head = json.loads(str(meta[()]))
        except RecursionError:
            raise SequenceFormatError("metadata", "nested too deeply") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SequenceFormatError("metadata", f"not valid JSON ({exc})") from None
        return cls._from_header(head, arrays)
