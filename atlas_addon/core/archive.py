"""A strict, bounded reader for the zip container of a model file (stdlib + numpy only).

Why not :mod:`zipfile`: a model file comes from anywhere, and ``zipfile`` trusts the archive. Its
failures leak as ``zlib.error``, ``NotImplementedError`` (an unknown compression method),
``OSError`` (a corrupt directory offset), ``struct.error``…, and it inflates whatever size a member
claims (an unknown member inflating to 6 GiB from 6 MB on disk). This module reads only what
``docs/model_format.md`` §1 allows and checks every number in the directory against the file
*before* anything is inflated:

* one end-of-central-directory record at the very end of the file (zip64 records understood),
  a single disk, at most :data:`MAX_MEMBERS` entries, the directory inside the file;
* per member: compression *stored* (0) or *deflate* (8) only, no encryption, the local header
  agreeing with the directory (name, method, sizes), the data inside the file, members never
  overlapping (the "overlapping files" zip bomb) and never reaching into the directory;
* inflation is bounded by the declared size (:class:`MemberStream` refuses a stream that produces
  one byte more or less than declared) and the CRC-32 is checked at the end.

Every failure raises :class:`NotAZipError` (not a zip / corrupt container) or
:class:`UnsupportedArchiveError` (a feature the format does not allow), naming the member's key
(its name without ``.npy``) or ``"<file>"``. What the members may be called and how large they may
be is the format's business (``model_format``); this module only promises the container is sound.
"""

from __future__ import annotations

import itertools
import struct
import zlib
from dataclasses import dataclass
from typing import BinaryIO

from .errors import NotAZipError, UnsupportedArchiveError

__all__ = ["MAX_MEMBERS", "Member", "MemberStream", "member_key", "read_directory"]

MAX_MEMBERS = 4096  # a model has ~60 keys (+3 per LOD); far more is not a model file
MAX_DIRECTORY_BYTES = 4 << 20  # 4096 entries with generous names and extras
ALLOWED_METHODS = {0: "stored", 8: "deflate"}
_METHOD_NAMES = {1: "shrink", 6: "implode", 9: "deflate64", 12: "bzip2", 14: "LZMA", 93: "zstandard", 95: "xz"}

_EOCD = struct.Struct("<4sHHHHIIH")  # end of central directory (22 bytes + comment)
_EOCD64_LOCATOR = struct.Struct("<4sIQI")  # 20 bytes
_EOCD64 = struct.Struct("<4sQHHIIQQQQ")  # 56 bytes (+ extensible data)
_CDIR = struct.Struct("<4sHHHHHHIIIHHHHHII")  # central directory entry (46 bytes + name, extra, comment)
_LOCAL = struct.Struct("<4sHHHHHIIIHH")  # local file header (30 bytes + name, extra)
_U16, _U32 = 0xFFFF, 0xFFFFFFFF
_CHUNK = 1 << 20

_FLAG_ENCRYPTED = 0x0001
_FLAG_DESCRIPTOR = 0x0008
_FLAG_STRONG_ENCRYPTION = 0x0040
_FLAG_UTF8 = 0x0800
_FLAG_MASKED_HEADER = 0x2000


def member_key(name: str) -> str:
    """The model key a member name stands for (``template.npy`` -> ``template``), for messages."""
    return name[:-4] if name.endswith(".npy") else name


@dataclass(frozen=True)
class Member:
    """One archive member as the central directory describes it (all numbers checked)."""

    name: str
    method: int
    flags: int
    crc: int
    compressed_size: int
    size: int
    header_offset: int
    data_offset: int  # first byte of the member's (compressed) data

    @property
    def key(self) -> str:
        return member_key(self.name)

    @property
    def data_end(self) -> int:
        return self.data_offset + self.compressed_size


# ------------------------------------------------------------------------------------------------
# directory
# ------------------------------------------------------------------------------------------------


def _read_at(fh: BinaryIO, offset: int, n: int, what: str, key: str = "<file>") -> bytes:
    fh.seek(offset)
    data = fh.read(n)
    if len(data) != n:
        raise NotAZipError(key, f"truncated archive: {what} at byte {offset} is cut off")
    return data


def _find_end_record(fh: BinaryIO, file_size: int) -> tuple[int, tuple]:
    """Position and fields of the end record; it must end the file exactly (comment included)."""
    if file_size < _EOCD.size:
        raise NotAZipError(
            "<file>", f"not a zip archive ({file_size} bytes, too small; an .npz model file is expected)"
        )
    tail_len = min(file_size, _EOCD.size + _U16)
    tail = _read_at(fh, file_size - tail_len, tail_len, "end record")
    pos = tail.rfind(b"PK\x05\x06")
    while pos >= 0:
        if pos + _EOCD.size <= tail_len:
            fields = _EOCD.unpack_from(tail, pos)
            if pos + _EOCD.size + fields[7] == tail_len:
                return file_size - tail_len + pos, fields
        pos = tail.rfind(b"PK\x05\x06", 0, pos)
    raise NotAZipError("<file>", "not a zip archive (no end-of-archive record; an .npz model file is expected)")


def _zip64_end_record(fh: BinaryIO, eocd_pos: int) -> tuple[int, tuple]:
    """Position and (disk, cd disk, entries here, entries, cd size, cd offset) of the zip64 record."""
    if eocd_pos < _EOCD64_LOCATOR.size:
        raise NotAZipError("<file>", "zip64 end record locator missing")
    loc = _EOCD64_LOCATOR.unpack(_read_at(fh, eocd_pos - _EOCD64_LOCATOR.size, _EOCD64_LOCATOR.size, "locator"))
    if loc[0] != b"PK\x06\x07" or loc[1] != 0 or loc[3] != 1:
        raise NotAZipError("<file>", "corrupt zip64 end record locator (multi-disk archives are not supported)")
    rec_pos = loc[2]
    if rec_pos + _EOCD64.size > eocd_pos - _EOCD64_LOCATOR.size:
        raise NotAZipError("<file>", f"zip64 end record offset {rec_pos} points outside the archive")
    rec = _EOCD64.unpack(_read_at(fh, rec_pos, _EOCD64.size, "zip64 end record"))
    if rec[0] != b"PK\x06\x06":
        raise NotAZipError("<file>", "corrupt zip64 end record")
    return rec_pos, rec[4:10]


def _directory_extent(fh: BinaryIO, file_size: int) -> tuple[int, int, int]:
    """(entry count, directory offset, directory size), zip64 records followed, all bounds-checked."""
    eocd_pos, (_, disk, cd_disk, n_disk, n_total, cd_size, cd_offset, _) = _find_end_record(fh, file_size)
    end = eocd_pos
    if _U16 in (n_disk, n_total) or _U32 in (cd_size, cd_offset):
        end, (disk, cd_disk, n_disk, n_total, cd_size, cd_offset) = _zip64_end_record(fh, eocd_pos)
    if disk != 0 or cd_disk != 0:
        raise UnsupportedArchiveError("<file>", "multi-disk (split) archives are not supported")
    if n_disk != n_total:
        raise NotAZipError("<file>", f"end record entry counts disagree ({n_disk} vs {n_total})")
    if n_total > MAX_MEMBERS:
        raise UnsupportedArchiveError("<file>", f"{n_total} members; a model file has at most {MAX_MEMBERS}")
    if cd_size > MAX_DIRECTORY_BYTES or cd_size < n_total * _CDIR.size:
        raise NotAZipError("<file>", f"central directory size {cd_size} is implausible for {n_total} entries")
    if cd_offset + cd_size > end:
        raise NotAZipError("<file>", f"central directory [{cd_offset}, {cd_offset + cd_size}) runs past its end record")
    return n_total, cd_offset, cd_size


def _zip64_values(extra: bytes, wanted: list[str], key: str) -> dict[str, int]:
    """Values the zip64 extra field (id 0x0001) carries, in the order the spec fixes (sizes and
    offset 8 bytes each, the disk number 4)."""
    pos = 0
    while pos + 4 <= len(extra):
        tag, size = struct.unpack_from("<HH", extra, pos)
        body = extra[pos + 4 : pos + 4 + size]
        if len(body) != size:
            raise NotAZipError(key, "corrupt extra field")
        if tag == 0x0001:
            widths = [4 if w == "disk" else 8 for w in wanted]
            if size < sum(widths):
                raise NotAZipError(key, "zip64 extra field too short")
            out, at = {}, 0
            for w, n in zip(wanted, widths):
                out[w] = int.from_bytes(body[at : at + n], "little")
                at += n
            return out
        pos += 4 + size
    if wanted:
        raise NotAZipError(key, "zip64 sizes announced but the zip64 extra field is missing")
    return {}


def _decode_name(raw: bytes, flags: int) -> str:
    # Names are ASCII in a valid model file; any decoding that never fails is enough to name the member.
    return raw.decode("utf-8", "replace") if flags & _FLAG_UTF8 else raw.decode("cp437")


def _parse_entry(cd: bytes, pos: int) -> tuple[dict, int]:
    if pos + _CDIR.size > len(cd):
        raise NotAZipError("<file>", "central directory is shorter than its entry count")
    f = _CDIR.unpack_from(cd, pos)
    if f[0] != b"PK\x01\x02":
        raise NotAZipError("<file>", f"corrupt central directory entry at directory byte {pos}")
    flags, method, crc, csize, usize = f[3], f[4], f[7], f[8], f[9]
    n_name, n_extra, n_comment, disk, offset = f[10], f[11], f[12], f[13], f[16]
    end = pos + _CDIR.size + n_name + n_extra + n_comment
    if end > len(cd):
        raise NotAZipError("<file>", "central directory entry runs past the directory")
    raw = cd[pos + _CDIR.size : pos + _CDIR.size + n_name]
    name = _decode_name(raw, flags)
    key = member_key(name)
    extra = cd[pos + _CDIR.size + n_name : pos + _CDIR.size + n_name + n_extra]
    wanted = [w for w, v in (("size", usize), ("compressed_size", csize), ("header_offset", offset)) if v == _U32]
    if disk == _U16:
        wanted.append("disk")
    z64 = _zip64_values(extra, wanted, key)
    entry = dict(name=name, raw=raw, flags=flags, method=method, crc=crc, disk=disk, key=key)
    entry.update(size=usize, compressed_size=csize, header_offset=offset)
    entry.update(z64)
    return entry, end


def _check_entry_features(e: dict) -> None:
    key = e["key"]
    if e["disk"] != 0:
        raise UnsupportedArchiveError(key, "member on another disk: multi-disk archives are not supported")
    if e["flags"] & (_FLAG_ENCRYPTED | _FLAG_STRONG_ENCRYPTION | _FLAG_MASKED_HEADER):
        raise UnsupportedArchiveError(key, "encrypted member; model files are never encrypted")
    if e["method"] not in ALLOWED_METHODS:
        what = _METHOD_NAMES.get(e["method"], "unknown")
        raise UnsupportedArchiveError(
            key, f"compression method {e['method']} ({what}) is not allowed: only stored (0) and deflate (8)"
        )
    if e["method"] == 0 and e["size"] != e["compressed_size"]:
        raise NotAZipError(key, f"stored member declares {e['size']} bytes but occupies {e['compressed_size']}")


def _local_data_offset(fh: BinaryIO, e: dict, file_size: int) -> int:
    """Check the local header against the directory entry; return where the member's data starts."""
    key, offset = e["key"], e["header_offset"]
    if offset + _LOCAL.size > file_size:
        raise NotAZipError(key, f"local header offset {offset} points outside the file")
    f = _LOCAL.unpack(_read_at(fh, offset, _LOCAL.size, "local header", key))
    if f[0] != b"PK\x03\x04":
        raise NotAZipError(key, f"no local header at byte {offset}")
    flags, method, csize, usize, n_name, n_extra = f[2], f[3], f[7], f[8], f[9], f[10]
    head = _read_at(fh, offset + _LOCAL.size, n_name + n_extra, "local header name", key)
    if head[:n_name] != e["raw"] or method != e["method"]:
        raise NotAZipError(key, "local header disagrees with the central directory (name or compression method)")
    if flags & (_FLAG_ENCRYPTED | _FLAG_STRONG_ENCRYPTION):
        raise UnsupportedArchiveError(key, "encrypted member; model files are never encrypted")
    if not flags & _FLAG_DESCRIPTOR:  # sizes are in the local header too: they must agree
        # a local zip64 extra holds both sizes whenever either overflows (APPNOTE 4.5.3)
        wanted = ["size", "compressed_size"] if _U32 in (usize, csize) else []
        z64 = _zip64_values(head[n_name:], wanted, key)
        usize, csize = z64.get("size", usize), z64.get("compressed_size", csize)
        if (usize, csize) != (e["size"], e["compressed_size"]):
            raise NotAZipError(key, "local header sizes disagree with the central directory")
    return offset + _LOCAL.size + n_name + n_extra


def read_directory(fh: BinaryIO, file_size: int) -> list[Member]:
    """Every member of the archive, checked against the file; reads only headers, inflates nothing."""
    n, cd_offset, cd_size = _directory_extent(fh, file_size)
    cd = _read_at(fh, cd_offset, cd_size, "central directory")
    entries, pos = [], 0
    for _ in range(n):
        entry, pos = _parse_entry(cd, pos)
        entries.append(entry)
    if pos != cd_size:
        raise NotAZipError("<file>", f"central directory holds {cd_size - pos} bytes beyond its {n} entries")
    members = []
    for e in entries:
        _check_entry_features(e)
        data_offset = _local_data_offset(fh, e, file_size)
        m = Member(
            e["name"],
            e["method"],
            e["flags"],
            e["crc"],
            e["compressed_size"],
            e["size"],
            e["header_offset"],
            data_offset,
        )
        if m.data_end > cd_offset:
            raise NotAZipError(m.key, f"member data [{m.data_offset}, {m.data_end}) runs into the central directory")
        members.append(m)
    ordered = sorted(members, key=lambda m: m.header_offset)
    for a, b in itertools.pairwise(ordered):
        if b.header_offset < a.data_end:
            raise NotAZipError(b.key, f"member overlaps {a.name!r} (overlapping members are refused)")
    return members


# ------------------------------------------------------------------------------------------------
# bounded inflation
# ------------------------------------------------------------------------------------------------


class MemberStream:
    """The decompressed bytes of one member, never more than its declared size.

    ``read(n)`` returns exactly ``min(n, remaining)`` bytes (inflating only what is asked for);
    ``finish()`` checks that the data ended exactly at the declared size and that the CRC matches.
    Memory: the compressed input is fed in 1 MiB chunks and zlib's output is capped per call.
    """

    def __init__(self, fh: BinaryIO, member: Member):
        self._fh = fh
        self.member = member
        self._pos = member.data_offset  # next compressed byte to read
        self._in_left = member.compressed_size
        self._out_left = member.size
        self._crc = 0
        self._inflate = zlib.decompressobj(-15) if member.method == 8 else None
        self._tail = b""  # compressed input not yet consumed by zlib

    def _next_input(self, limit: int = _CHUNK) -> bytes:
        n = min(limit, self._in_left)
        data = _read_at(self._fh, self._pos, n, "member data", self.member.key) if n else b""
        self._pos += n
        self._in_left -= n
        return data

    def _produce(self, want: int) -> bytes:
        """Up to ``want`` (> 0) bytes of output; b'' only when nothing more comes out."""
        if self._inflate is None:
            return self._next_input(min(want, _CHUNK))
        try:
            while True:
                data = self._tail or self._next_input()
                out = self._inflate.decompress(data, want)
                self._tail = self._inflate.unconsumed_tail
                if out or self._inflate.eof or not (data or self._tail):
                    return out
        except zlib.error as exc:
            raise NotAZipError(self.member.key, f"corrupt deflate data ({exc})") from None

    def read(self, n: int) -> bytes:
        n = min(n, self._out_left)
        parts, got = [], 0
        while got < n:
            out = self._produce(n - got)
            if not out:
                raise NotAZipError(
                    self.member.key, f"member data ends {self._out_left - got} bytes before its declared size"
                )
            parts.append(out)
            got += len(out)
        data = b"".join(parts)
        self._out_left -= len(data)
        self._crc = zlib.crc32(data, self._crc)
        return data

    def read_into(self, buf: memoryview) -> None:
        """Fill ``buf`` (exactly the remaining size) chunk by chunk: no second full-size copy."""
        pos = 0
        while pos < len(buf):
            chunk = self.read(min(_CHUNK, len(buf) - pos))
            buf[pos : pos + len(chunk)] = chunk
            pos += len(chunk)

    def finish(self) -> None:
        """The member must end exactly at its declared size with a matching CRC-32."""
        key = self.member.key
        if self._out_left:
            raise NotAZipError(key, f"{self._out_left} declared bytes were not read")
        if self._inflate is not None:
            if self._produce(1):
                raise NotAZipError(key, "member inflates beyond its declared size")
            if not self._inflate.eof:
                raise NotAZipError(key, "deflate stream is truncated")
            if self._tail or self._inflate.unused_data or self._in_left:
                raise NotAZipError(key, "compressed data continues after the end of the deflate stream")
        if self._crc != self.member.crc:
            raise NotAZipError(key, "CRC-32 mismatch: the member's data is corrupt")
