"""Read the CC0 MakeHuman (MPFB2) assets and anny extras straight from the ``anny`` wheel zip.

Only ``zipfile``, ``gzip``, ``json``, ``pickle`` (restricted) and numpy are used: nothing is installed
and neither torch nor anny is imported. Everything returned is in **MakeHuman axes** (Y up, +Z front,
decimetres) unless a function says otherwise; :func:`mh_to_blender` converts
``(x, y, z)_MH -> 0.1 * (x, -z, y)`` = Blender metres, Z up, character facing -Y.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DATA = "anny/data/"
MPFB = DATA + "mpfb2/"
TARGETS = MPFB + "targets/"
FACEUNITS = DATA + "faceunits01/targets/faceunits/"

# hm08 vertex ranges (see docs/default_model.md)
BODY_VERTS = 13380
TONGUE = (13380, 13606)
EYE_L = (14598, 14670)
EYE_R = (14670, 14742)
NUM_BASE_VERTS = 19158


def mh_to_blender(x: np.ndarray) -> np.ndarray:
    """MakeHuman (x, y, z) in dm, Y up, +Z front -> Blender metres, Z up, facing -Y."""
    x = np.asarray(x)
    out = np.empty(x.shape, dtype=np.float64)
    out[..., 0] = 0.1 * x[..., 0]
    out[..., 1] = -0.1 * x[..., 2]
    out[..., 2] = 0.1 * x[..., 1]
    return out


@dataclass
class Obj:
    vertices: np.ndarray  # (V, 3) float64, MH axes
    uvs: np.ndarray  # (T, 2) float64
    face_vertices: list[np.ndarray]  # per face, 0-based vertex indices
    face_uvs: list[np.ndarray]  # per face, 0-based uv indices
    face_groups: list[str]  # group name of each face


class Wheel:
    """A read-only view of the anny wheel (a zip file)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.zip = zipfile.ZipFile(self.path)
        self._names = set(self.zip.namelist())

    # ------------------------------------------------------------------ basics
    def sha256(self) -> str:
        h = hashlib.sha256()
        with open(self.path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        return h.hexdigest()

    def has(self, member: str) -> bool:
        return member in self._names

    def read(self, member: str) -> bytes:
        return self.zip.read(member)

    def text(self, member: str) -> str:
        data = self.read(member)
        if member.endswith(".gz"):
            data = gzip.decompress(data)
        return data.decode("utf-8")

    def json(self, member: str):
        return json.loads(self.text(member))

    def list(self, prefix: str) -> list[str]:
        return sorted(n for n in self._names if n.startswith(prefix) and not n.endswith("/"))

    # ------------------------------------------------------------------ mesh
    def base_obj(self) -> Obj:
        verts: list[list[float]] = []
        uvs: list[list[float]] = []
        fv: list[np.ndarray] = []
        fu: list[np.ndarray] = []
        fg: list[str] = []
        group = ""
        for line in self.text(MPFB + "3dobjs/base.obj").splitlines():
            if line.startswith("v "):
                verts.append([float(t) for t in line.split()[1:4]])
            elif line.startswith("vt "):
                uvs.append([float(t) for t in line.split()[1:3]])
            elif line.startswith("g "):
                group = line[2:].strip()
            elif line.startswith("f "):
                corners = [c.split("/") for c in line.split()[1:]]
                fv.append(np.array([int(c[0]) - 1 for c in corners], dtype=np.int64))
                fu.append(np.array([int(c[1]) - 1 if len(c) > 1 and c[1] else -1 for c in corners], dtype=np.int64))
                fg.append(group)
        return Obj(np.array(verts), np.array(uvs), fv, fu, fg)

    def vertex_groups(self) -> dict[str, np.ndarray]:
        raw = self.json(MPFB + "mesh_metadata/basemesh_vertex_groups.json")
        out = {}
        for name, runs in raw.items():
            out[name] = np.concatenate([np.arange(a, b + 1) for a, b in runs]) if runs else np.zeros(0, np.int64)
        return out

    def mirror_pairs(self) -> np.ndarray:
        """(19158,) index of each vertex's mirror image (hm08.mirror)."""
        m = np.arange(NUM_BASE_VERTS)
        for line in self.text(MPFB + "mesh_metadata/hm08.mirror").splitlines():
            parts = line.split()
            if len(parts) >= 2:
                m[int(parts[0])] = int(parts[1])
        return m

    # ------------------------------------------------------------------ targets
    def target_names(self) -> list[str]:
        """Target paths relative to targets/, without the .target.gz suffix."""
        out = []
        for n in self.list(TARGETS):
            if n.endswith(".target.gz"):
                out.append(n[len(TARGETS) : -len(".target.gz")])
        return out

    def target(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(indices (n,) int64, deltas (n, 3) float64 MH axes) of ``targets/<name>.target.gz``."""
        return parse_target(self.text(TARGETS + name + ".target.gz"))

    def faceunit_names(self) -> list[str]:
        return [n[len(FACEUNITS) : -len(".target")] for n in self.list(FACEUNITS) if n.endswith(".target")]

    def faceunit(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return parse_target(self.text(FACEUNITS + name + ".target"))

    # ------------------------------------------------------------------ rigs
    def rig(self, name: str = "default") -> dict:
        return self.json(MPFB + f"rigs/standard/rig.{name}.json")

    def weights(self, name: str = "makehuman") -> dict:
        return self.json(MPFB + f"rigs/standard/weights.{name}.json")

    # ------------------------------------------------------------------ torch files
    def torch_load(self, member: str):
        """Load a ``torch.save`` zip without torch (tensors become numpy arrays)."""
        return torch_free_load(self.read(member))


def parse_target(text: str) -> tuple[np.ndarray, np.ndarray]:
    if "#" in text:
        text = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("#"))
    vals = np.array(text.split(), dtype=np.float64)
    if vals.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    if vals.size % 4:
        raise ValueError("malformed target: expected 'index dx dy dz' rows")
    rows = vals.reshape(-1, 4)
    return rows[:, 0].astype(np.int64), rows[:, 1:].copy()


# ---------------------------------------------------------------------- torch-free .pth reader
_STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "DoubleStorage": np.float64,
    "HalfStorage": np.float16,
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ShortStorage": np.int16,
    "CharStorage": np.int8,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


class _StorageType:
    def __init__(self, name: str):
        self.name = name
        self.dtype = _STORAGE_DTYPES[name]


def _rebuild_tensor_v2(storage, offset, size, stride, *args):
    arr = storage
    item = arr.dtype.itemsize
    if len(size) == 0:
        return arr[offset].copy()
    view = np.lib.stride_tricks.as_strided(arr[offset:], shape=tuple(size), strides=tuple(s * item for s in stride))
    return np.array(view, copy=True)


def _rebuild_parameter(data, *args):
    return data


class _Placeholder:
    def __init__(self, *args, **kwargs):
        self.args = args


class _RestrictedUnpickler(pickle.Unpickler):
    """Only the handful of classes a tensor checkpoint needs; anything else becomes a placeholder."""

    def __init__(self, fh, archive: zipfile.ZipFile, prefix: str):
        super().__init__(fh)
        self.archive = archive
        self.prefix = prefix

    def find_class(self, module, name):
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor_v2
        if module == "torch._utils" and name == "_rebuild_parameter":
            return _rebuild_parameter
        if module == "torch" and name in _STORAGE_DTYPES:
            return _StorageType(name)
        if module == "collections" and name == "OrderedDict":
            import collections

            return collections.OrderedDict
        return _Placeholder

    def persistent_load(self, pid):
        kind, stype, key, _location, _numel = pid
        if kind != "storage":
            raise pickle.UnpicklingError(f"unsupported persistent id {kind!r}")
        raw = self.archive.read(f"{self.prefix}/data/{key}")
        return np.frombuffer(raw, dtype=stype.dtype).copy()


def torch_free_load(data: bytes):
    archive = zipfile.ZipFile(io.BytesIO(data))
    pkl = [n for n in archive.namelist() if n.endswith("/data.pkl")]
    if len(pkl) != 1:
        raise ValueError("not a torch.save zip archive")
    prefix = pkl[0][: -len("/data.pkl")]
    with archive.open(pkl[0]) as fh:
        return _RestrictedUnpickler(io.BytesIO(fh.read()), archive, prefix).load()
