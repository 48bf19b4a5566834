"""BVH files without Blender: a strict reader that validates a file before anything imports it,
and forward kinematics with the interpretation Blender's bundled importer uses.

Why a reader of our own when Blender's importer does the import: Blender's ``import_anim.bvh`` raises
arbitrary Python exceptions on broken files (or silently imports fewer frames from a truncated one),
and it cannot say *which* joints a file has before it builds an armature. :func:`read_bvh` checks the
whole file first (hierarchy grammar, channel names, frame count, values per line, finiteness, size)
and raises :class:`~atlas_addon.core.errors.BvhFormatError` naming the line. Its result also drives
the name mapping and the axis detection of the retargeting (``core/retarget.py``).

Interpretation (identical to Blender's importer, ``io_anim_bvh/import_bvh.py``, verified by the
tests against it):

* joints have no rest rotation: the rest pose is all joint frames aligned with the file's axes;
* rotation channels listed in the order ``A B C`` give ``R = R_A · R_B · R_C`` (the first listed is the
  outermost), angles in degrees;
* position channels hold the joint's **absolute** local position (they replace the OFFSET; a file
  written by Blender's exporter has the rest offset in OFFSET *and* in the channels, so adding the
  two would double it);
* world transform ``W(j) = W(parent) · T(p_j) · R_j`` with ``p_j`` = position channels or OFFSET.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import BvhFormatError

__all__ = ["MAX_BVH_BYTES", "BvhFile", "BvhJoint", "bvh_forward", "parse_bvh", "read_bvh"]

MAX_BVH_BYTES = 512 * 1024 * 1024  # refuse larger files before reading them (a 100k-frame CMU clip is ~60 MB)
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {c.lower(): c for c in CHANNEL_NAMES}


@dataclass
class BvhJoint:
    name: str
    parent: int  # index into BvhFile.joints, -1 for a ROOT
    offset: np.ndarray  # (3,) file units, parent frame (= file axes: BVH joints have no rest rotation)
    channels: tuple[str, ...]  # canonical channel names in file order
    first_channel: int  # column of the first channel in the motion table
    end_site: np.ndarray | None = None  # (3,) offset of the End Site, if any

    @property
    def rotation_order(self) -> str:
        """Rotation channel axes in file order, e.g. "ZXY" (empty if the joint has no rotation)."""
        return "".join(c[0] for c in self.channels if c.endswith("rotation"))

    @property
    def has_position(self) -> bool:
        return any(c.endswith("position") for c in self.channels)


@dataclass
class BvhFile:
    path: str
    joints: list[BvhJoint]
    frame_time: float  # seconds, as written (6 decimals in most files: 1/30 reads as 0.033333)
    motion: np.ndarray  # (F, C) float64, degrees for rotations, file units for positions
    warnings: list[str] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def parents(self) -> np.ndarray:
        return np.array([j.parent for j in self.joints], dtype=np.int64)

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def num_channels(self) -> int:
        return int(self.motion.shape[1])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def offsets(self) -> np.ndarray:
        return np.array([j.offset for j in self.joints], dtype=np.float64).reshape(-1, 3)

    @property
    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions of the rest pose (OFFSETs accumulated), file units and axes."""
        out = np.zeros((len(self.joints), 3))
        for i, j in enumerate(self.joints):
            out[i] = j.offset + (out[j.parent] if j.parent >= 0 else 0.0)
        return out

    def end_site_position(self, index: int) -> np.ndarray | None:
        """Rest position of joint ``index``'s End Site (file units), or None."""
        j = self.joints[index]
        if j.end_site is None:
            return None
        return self.rest_positions[index] + j.end_site


def _fail(path: str, problem: str, line: int = 0):
    raise BvhFormatError(path, problem, line)


def _float(path: str, tok: str, lineno: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        _fail(path, f"{what}: {tok!r} is not a number", lineno)
    if not math.isfinite(v):
        _fail(path, f"{what}: {tok!r} is not finite", lineno)
    return v


def read_bvh(path: str | Path, max_bytes: int = MAX_BVH_BYTES) -> BvhFile:
    """Read and validate a BVH file (size checked before reading). Raises BvhFormatError."""
    p = Path(path)
    name = str(p)
    if not p.is_file():
        _fail(name, "no such file")
    size = p.stat().st_size
    if size == 0:
        _fail(name, "the file is empty")
    if size > max_bytes:
        _fail(name, f"the file is {size / 2**20:.0f} MiB, more than the {max_bytes / 2**20:.0f} MiB accepted")
    raw = p.read_bytes()
    if b"\x00" in raw:
        _fail(name, "binary data (NUL bytes): not a BVH text file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # joint names in old files; the grammar itself is ASCII
    return parse_bvh(text, name)


def parse_bvh(text: str, path: str = "<bvh>") -> BvhFile:
    """Parse BVH text (see :func:`read_bvh`)."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    toks: list[tuple[int, list[str]]] = [(i + 1, ln.split()) for i, ln in enumerate(lines)]
    toks = [(n, t) for n, t in toks if t]
    if not toks:
        _fail(path, "the file is empty")
    pos = 0

    def peek() -> tuple[int, list[str]]:
        if pos >= len(toks):
            _fail(path, "unexpected end of file in the HIERARCHY section (truncated?)", len(lines))
        return toks[pos]

    n0, t0 = toks[0]
    if t0[0].upper() != "HIERARCHY":
        _fail(path, f"expected 'HIERARCHY', found {' '.join(t0)[:40]!r}: not a BVH file", n0)
    pos = 1
    joints: list[BvhJoint] = []
    seen: set[str] = set()
    stack: list[int] = []  # open joints (-1 for an open End Site)
    channel_count = 0
    warnings: list[str] = []
    while True:
        n, t = peek()
        head = t[0].upper()
        if head in ("ROOT", "JOINT"):
            if head == "ROOT" and stack:
                _fail(path, "ROOT inside another joint", n)
            if head == "JOINT" and (not stack or stack[-1] < 0):
                _fail(path, "JOINT outside a joint", n)
            if len(t) < 2:
                _fail(path, f"{head} without a name", n)
            jname = "_".join(t[1:])  # Blender's importer joins names with spaces the same way
            if jname in seen:  # renamed like Blender's importer does (name.001, ...)
                k = 1
                while f"{jname}.{k:03d}" in seen:
                    k += 1
                warnings.append(f"duplicate joint name {jname!r} (line {n}) renamed to '{jname}.{k:03d}'")
                jname = f"{jname}.{k:03d}"
            seen.add(jname)
            pos += 1
            n, t = peek()
            if t != ["{"]:
                _fail(path, f"expected '{{' after {head} {jname}", n)
            pos += 1
            n, t = peek()
            if t[0].upper() != "OFFSET" or len(t) != 4:
                _fail(path, f"expected 'OFFSET x y z' for joint {jname!r}", n)
            off = np.array([_float(path, v, n, f"OFFSET of {jname!r}") for v in t[1:]])
            pos += 1
            n, t = peek()
            if t[0].upper() != "CHANNELS" or len(t) < 2:
                _fail(path, f"expected 'CHANNELS n ...' for joint {jname!r}", n)
            try:
                nch = int(t[1])
            except ValueError:
                _fail(path, f"CHANNELS count {t[1]!r} of {jname!r} is not an integer", n)
            if nch < 0 or nch > 6 or len(t) != 2 + nch:
                _fail(path, f"CHANNELS of {jname!r}: count {t[1]} does not match the {len(t) - 2} names", n)
            chans: list[str] = []
            for c in t[2:]:
                canon = _CHANNEL_LOOKUP.get(c.lower())
                if canon is None:
                    _fail(path, f"unknown channel {c!r} of joint {jname!r}", n)
                    continue  # unreachable: _fail raises
                if canon in chans:
                    _fail(path, f"channel {canon} listed twice for joint {jname!r}", n)
                chans.append(canon)
            parent = stack[-1] if stack else -1
            joints.append(BvhJoint(jname, parent, off, tuple(chans), channel_count))
            channel_count += nch
            stack.append(len(joints) - 1)
            pos += 1
        elif head == "END":
            if not stack or stack[-1] < 0:
                _fail(path, "End Site outside a joint", n)
            owner = stack[-1]
            pos += 1
            n, t = peek()
            if t != ["{"]:
                _fail(path, "expected '{' after End Site", n)
            pos += 1
            n, t = peek()
            if t[0].upper() != "OFFSET" or len(t) != 4:
                _fail(path, "expected 'OFFSET x y z' in End Site", n)
            joints[owner].end_site = np.array([_float(path, v, n, "End Site OFFSET") for v in t[1:]])
            pos += 1
            n, t = peek()
            if t != ["}"]:
                _fail(path, "expected '}' closing the End Site", n)
            pos += 1
        elif t == ["}"]:
            if not stack:
                _fail(path, "unbalanced '}'", n)
            stack.pop()
            pos += 1
        elif head == "MOTION":
            if stack:
                _fail(path, f"MOTION before joint {joints[stack[-1]].name!r} is closed (missing '}}')", n)
            pos += 1
            break
        else:
            _fail(path, f"unexpected {' '.join(t)[:40]!r} in the HIERARCHY section", n)
    if not joints:
        _fail(path, "the HIERARCHY section has no joints")
    if channel_count == 0:
        _fail(path, "no joint has channels: nothing to animate")
    # MOTION header
    if pos >= len(toks):
        _fail(path, "missing 'Frames:' after MOTION (truncated?)", len(lines))
    n, t = toks[pos]
    if len(t) != 2 or t[0].lower() != "frames:":
        _fail(path, "expected 'Frames: n' after MOTION", n)
    try:
        nframes = int(t[1])
    except ValueError:
        _fail(path, f"frame count {t[1]!r} is not an integer", n)
    if nframes < 1:
        _fail(path, f"the file has {nframes} frames: no motion to import", n)
    pos += 1
    if pos >= len(toks):
        _fail(path, "missing 'Frame Time:' (truncated?)", len(lines))
    n, t = toks[pos]
    if len(t) != 3 or t[0].lower() != "frame" or t[1].lower() != "time:":
        _fail(path, "expected 'Frame Time: seconds'", n)
    frame_time = _float(path, t[2], n, "Frame Time")
    if not frame_time > 0.0:
        _fail(path, f"Frame Time {t[2]} must be positive", n)
    pos += 1
    rows = toks[pos:]
    if len(rows) < nframes:
        got = len(rows)
        _fail(path, f"truncated: the header announces {nframes} frames but the file has {got}", len(lines))
    if len(rows) > nframes:
        warnings.append(f"{len(rows) - nframes} lines after the announced {nframes} frames were ignored")
        rows = rows[:nframes]
    for n, t in rows:
        if len(t) != channel_count:
            _fail(path, f"a frame has {len(t)} values, the hierarchy has {channel_count} channels (truncated?)", n)
    try:
        motion = np.array([t for _, t in rows], dtype=np.float64)
    except ValueError:
        for n, t in rows:  # find the offending line for the message
            for v in t:
                _float(path, v, n, "frame value")
        raise
    if not np.isfinite(motion).all():
        bad = int(np.nonzero(~np.isfinite(motion).all(axis=1))[0][0])
        _fail(path, "a frame value is not finite", rows[bad][0])
    return BvhFile(path, joints, frame_time, motion.reshape(nframes, channel_count), warnings)


def _axis_rotations(axis: str, angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros((*angles.shape, 3, 3))
    i = "XYZ".index(axis)
    a, b = (i + 1) % 3, (i + 2) % 3  # cyclic, so that +angle is counter-clockwise about the axis
    out[..., i, i] = 1.0
    out[..., a, a] = c
    out[..., b, b] = c
    out[..., b, a] = s
    out[..., a, b] = -s
    return out


def bvh_forward(bvh: BvhFile, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (F, J, 3, 3) and positions (F, J, 3) of every joint (file units and axes).

    Rotations are relative to the rest pose (BVH joints have no rest rotation), i.e. the world-space
    rotation deltas the retargeting transfers.
    """
    motion = bvh.motion if frames is None else bvh.motion[np.asarray(frames, dtype=np.int64)]
    F = motion.shape[0]
    J = len(bvh.joints)
    rot = np.zeros((F, J, 3, 3))
    posw = np.zeros((F, J, 3))
    for i, j in enumerate(bvh.joints):
        local = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        loc = np.broadcast_to(j.offset, (F, 3)).copy()
        for k, ch in enumerate(j.channels):
            col = motion[:, j.first_channel + k]
            if ch.endswith("rotation"):
                local = local @ _axis_rotations(ch[0], np.radians(col))
            else:
                loc[:, "XYZ".index(ch[0])] = col
        if j.has_position:  # position channels replace the whole offset (absent axes read as 0)
            for ax in range(3):
                if f"{'XYZ'[ax]}position" not in j.channels:
                    loc[:, ax] = 0.0
        if j.parent < 0:
            rot[:, i] = local
            posw[:, i] = loc
        else:
            rp = rot[:, j.parent]
            rot[:, i] = rp @ local
            posw[:, i] = posw[:, j.parent] + np.einsum("fij,fj->fi", rp, loc)
    return rot, posw
