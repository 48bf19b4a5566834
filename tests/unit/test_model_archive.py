"""Hostile containers: every broken or malicious zip raises a typed ModelFormatError naming the key,
and a zip bomb is refused from its headers, using a few MB at most.

The archives are crafted byte by byte (``craft_zip``) so the tests stay fast: a real deflate stream
of 6 GiB of zeros is 6 MB of repeated byte-aligned blocks (``zero_stream``), no gigabytes are ever
compressed, and the CRC of data we never read is left at 0.
"""

import io
import os
import resource
import struct
import subprocess
import sys
import textwrap
import tracemalloc
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from atlas_addon.core import errors as E
from atlas_addon.core import load_model
from atlas_addon.core import model_format as fmt
from atlas_addon.core.testing import make_test_model

ROOT = Path(__file__).resolve().parents[2]
MB = 1 << 20
PEAK_LIMIT = 100 * MB  # the bound above the process baseline


@pytest.fixture(scope="module")
def members():
    """The test model's members as raw .npy bytes (name -> bytes)."""
    model = make_test_model(ring=8, rings_per_tube=3)
    out = {}
    arrays = dict(model.arrays)
    arrays["metadata"] = fmt.metadata_array(model.metadata)
    for key, arr in sorted(arrays.items()):
        buf = io.BytesIO()
        np.lib.format.write_array(buf, arr if arr.ndim == 0 else np.ascontiguousarray(arr), allow_pickle=False)
        out[key + ".npy"] = buf.getvalue()
    return out


def npy_header(dtype, shape) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)), "fortran_order": False, "shape": shape}
    )
    return buf.getvalue()


def zero_stream(mib: int, prefix: bytes = b"") -> bytes:
    """A valid raw-deflate stream of ``prefix`` + ``mib`` MiB of zeros (~1 kB per MiB, built instantly)."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(prefix) + c.flush(zlib.Z_FULL_FLUSH)
    piece = c.compress(bytes(MB)) + c.flush(zlib.Z_FULL_FLUSH)
    return head + piece * mib + c.flush()


def deflate(data: bytes) -> bytes:
    c = zlib.compressobj(6, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush()


def craft_zip(entries, comment=b"", tamper=None, zip64_end=False) -> bytes:
    """Build an archive from dicts: name, data (the bytes as stored), method, size, crc, flags.

    ``size`` defaults to len(data) for stored members; sizes >= 4 GiB get zip64 extras.
    ``tamper(name, field, value)`` may change a central-directory field."""
    out, central = bytearray(), bytearray()
    for e in entries:
        name = e["name"].encode()
        data = e["data"]
        method = e.get("method", 8)
        size = e.get("size", len(data))
        crc = e.get("crc", zlib.crc32(data) if method == 0 else 0)
        flags = e.get("flags", 0)
        offset = len(out)
        big = size >= 0xFFFFFFFF or len(data) >= 0xFFFFFFFF
        usize32, csize32 = (0xFFFFFFFF, 0xFFFFFFFF) if big else (size, len(data))
        local_extra = struct.pack("<HHQQ", 1, 16, size, len(data)) if big else b""
        out += struct.pack(
            "<4sHHHHHIIIHH",
            b"PK\x03\x04",
            45,
            flags,
            method,
            0,
            0x21,
            crc,
            csize32,
            usize32,
            len(name),
            len(local_extra),
        )
        out += name + local_extra + data
        cd_extra = struct.pack("<HHQQ", 1, 16, size, len(data)) if big else b""
        fields = dict(method=method, crc=crc, csize=csize32, usize=usize32, offset=offset, flags=flags)
        if tamper:
            fields = tamper(e["name"], fields)
        central += struct.pack(
            "<4sHHHHHHIIIHHHHHII",
            b"PK\x01\x02",
            45,
            45,
            fields["flags"],
            fields["method"],
            0,
            0x21,
            fields["crc"],
            fields["csize"],
            fields["usize"],
            len(name),
            len(cd_extra),
            0,
            0,
            0,
            0o644 << 16,
            fields["offset"],
        )
        central += name + cd_extra
    cd_offset = len(out)
    out += central
    n = len(entries)
    if zip64_end:  # zip64 end record + locator; the classic record then only says "see zip64"
        rec_pos = len(out)
        out += struct.pack("<4sQHHIIQQQQ", b"PK\x06\x06", 44, 45, 45, 0, 0, n, n, len(central), cd_offset)
        out += struct.pack("<4sIQI", b"PK\x06\x07", 0, rec_pos, 1)
        out += struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, len(comment))
    else:
        out += struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, n, n, len(central), cd_offset, len(comment))
    return bytes(out + comment)


def entries_of(members, method=8, overrides=None):
    """Valid entries for every member (stored or deflated), with per-name overrides."""
    out = []
    for name, raw in members.items():
        data = deflate(raw) if method == 8 else raw
        e = dict(name=name, data=data, method=method, size=len(raw), crc=zlib.crc32(raw))
        e.update((overrides or {}).get(name, {}))
        out.append(e)
    return out


def load_bytes(tmp_path, data: bytes, name="m.npz"):
    path = tmp_path / name
    path.write_bytes(data)
    return load_model(path, cache=False)


def refused(tmp_path, data, err=E.ModelFormatError):
    with pytest.raises(err) as info:
        load_bytes(tmp_path, data)
    assert isinstance(info.value, E.ModelFormatError)
    assert info.value.key in str(info.value)
    return info.value


def test_crafted_archive_of_the_test_model_loads(tmp_path, members):
    """The crafting helper itself writes valid archives (stored and deflated)."""
    for method in (0, 8):
        m = load_bytes(tmp_path, craft_zip(entries_of(members, method)), f"ok{method}.npz")
        assert m.num_joints == 18


def test_zip64_end_record_and_comment_load(tmp_path, members):
    m = load_bytes(tmp_path, craft_zip(entries_of(members), comment=b"a comment", zip64_end=True))
    assert m.num_joints == 18
    data = bytearray(craft_zip(entries_of(members), zip64_end=True))
    loc = data.rindex(b"PK\x06\x07")
    struct.pack_into("<Q", data, loc + 8, 1 << 40)  # zip64 record offset outside the file
    refused(tmp_path, bytes(data), E.NotAZipError)


def test_numpy_savez_files_load(tmp_path):
    """np.savez / np.savez_compressed (zip64 local headers, Fortran-ordered members) are accepted."""
    model = make_test_model(ring=8, rings_per_tube=3)
    arrays = dict(model.arrays)
    arrays["skeleton_basis"] = np.asfortranarray(arrays["skeleton_basis"])
    for save in (np.savez, np.savez_compressed):
        path = tmp_path / f"{save.__name__}.npz"
        save(path, metadata=fmt.metadata_array(model.metadata), **arrays)
        loaded = load_model(path, cache=False)
        np.testing.assert_array_equal(loaded.skeleton_basis, model.skeleton_basis)


# ------------------------------------------------------------------------------------------------
# the untyped exceptions of the issue, one test each
# ------------------------------------------------------------------------------------------------


def test_corrupt_deflate_data_is_typed_not_zlib_error(tmp_path, members):
    """Bit flips in deflate data gave zlib.error."""
    entries = entries_of(members)
    e = next(e for e in entries if e["name"] == "shape_basis.npy")
    e["data"] = b"\xff" + e["data"][1:]  # reserved block type
    err = refused(tmp_path, craft_zip(entries), E.NotAZipError)
    assert err.key == "shape_basis"


def test_corrupt_compression_method_is_typed_not_not_implemented(tmp_path, members):
    """A corrupt compression-method byte gave NotImplementedError."""
    data = craft_zip(entries_of(members, overrides={}))
    buf = bytearray(data)
    pos = buf.index(b"PK\x01\x02")  # first central entry
    struct.pack_into("<H", buf, pos + 10, 0x6363)
    err = refused(tmp_path, bytes(buf), E.UnsupportedArchiveError)
    assert "compression method" in err.problem


def test_corrupt_end_of_archive_offsets_are_typed_not_oserror(tmp_path, members):
    """A corrupt directory size/offset in the end record gave OSError (negative seek)."""
    data = craft_zip(entries_of(members))
    eocd = data.rindex(b"PK\x05\x06")
    for field_offset, value in ((12, 0x7FFFFFFF), (16, 0x7FFFFFF0), (12, 0), (10, 999)):
        buf = bytearray(data)
        struct.pack_into("<I" if field_offset != 10 else "<H", buf, eocd + field_offset, value)
        refused(tmp_path, bytes(buf), E.NotAZipError)


def test_deeply_nested_metadata_is_typed_not_recursion_error(tmp_path, members):
    """Deeply nested metadata JSON gave RecursionError."""
    import json

    meta = json.loads(str(np.load(io.BytesIO(members["metadata.npy"]))[()]))
    text = json.dumps(meta)[:-1] + ', "deep": ' + "[" * 100000 + "]" * 100000 + "}"
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array(text))
    m = dict(members)
    m["metadata.npy"] = buf.getvalue()
    err = refused(tmp_path, craft_zip(entries_of(m)), E.MetadataError)
    assert "deep" in err.problem


def test_symlink_loop_is_typed_not_runtime_error(tmp_path):
    """A symlink loop gave RuntimeError (Path.resolve)."""
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    a.symlink_to(b)
    b.symlink_to(a)
    with pytest.raises(E.FileReadError):
        load_model(a)
    with pytest.raises(E.FileReadError):
        load_model(a, cache=False)


def test_directory_and_fifo_are_refused_without_blocking(tmp_path):
    with pytest.raises(E.FileReadError):
        load_model(tmp_path, cache=False)
    fifo = tmp_path / "pipe.npz"
    os.mkfifo(fifo)
    with pytest.raises(E.FileReadError, match="regular file"):
        load_model(fifo, cache=False)


# ------------------------------------------------------------------------------------------------
# zip bombs: refused from the headers, bounded memory
# ------------------------------------------------------------------------------------------------


def bomb_unknown_member(members) -> bytes:
    """The issue's 6.3 MB file: a valid model plus an unknown member inflating to 6 GiB."""
    entries = entries_of(members)
    entries.append(dict(name="payload.npy", data=zero_stream(6144), size=6144 * MB))
    return craft_zip(entries)


def bomb_declared_template(members) -> bytes:
    """The issue's 2.1 MB file: template.npy declares (and inflates to) 2 GiB."""
    n = (2048 * MB) // 12
    head = npy_header("<f4", (n, 3))
    entries = entries_of(members)
    for e in entries:
        if e["name"] == "template.npy":
            e.update(data=zero_stream(2048, head), size=len(head) + 2048 * MB, crc=0)
    return craft_zip(entries)


def bomb_expansion(members) -> bytes:
    """Within the 2 GiB budget but inflating ×1000: refused by the expansion bound, from the directory."""
    head = npy_header("<f4", ((200 * MB) // 12, 3))
    entries = entries_of(members)
    for e in entries:
        if e["name"] == "template.npy":
            e.update(data=zero_stream(200, head), size=len(head) + 200 * MB, crc=0)
    return craft_zip(entries)


def bomb_lying_size(members) -> bytes:
    """A member whose stream inflates far beyond its declared (small, valid) size."""
    raw = members["template.npy"]
    entries = entries_of(members)
    for e in entries:
        if e["name"] == "template.npy":
            e.update(data=zero_stream(256, raw), size=len(raw))
    return craft_zip(entries)


def bomb_many_members(members) -> bytes:
    """Many moderate declared sizes adding up to more than the archive budget (LOD members)."""
    import json

    meta = json.loads(str(np.load(io.BytesIO(members["metadata.npy"]))[()]))
    entries = entries_of(members)
    names = [f"x{i}" for i in range(12)]
    meta["lod_names"] = [*meta["lod_names"], *names]
    buf = io.BytesIO()
    np.lib.format.write_array(buf, fmt.metadata_array(meta))
    for e in entries:
        if e["name"] == "metadata.npy":
            e.update(data=deflate(buf.getvalue()), size=len(buf.getvalue()), crc=zlib.crc32(buf.getvalue()))
    stream = zero_stream(200)
    for n in names:
        for what in ("faces", "vertices", "weights"):
            entries.append(dict(name=f"lod_{n}_{what}.npy", data=stream, size=200 * MB))
    return craft_zip(entries)


BOMBS = {
    "unknown member 6 GiB": (bomb_unknown_member, E.UnexpectedKeyError, "payload"),
    "template declares 2 GiB": (bomb_declared_template, E.SizeLimitError, "template"),
    "template inflates x1000": (bomb_expansion, E.SizeLimitError, "template"),
    "stream longer than declared": (bomb_lying_size, E.NotAZipError, "template"),
    "members adding up beyond the budget": (bomb_many_members, E.SizeLimitError, None),
}


@pytest.mark.parametrize("name", list(BOMBS))
def test_zip_bombs_are_refused_within_the_memory_bound(tmp_path, members, name):
    build, err, key = BOMBS[name]
    path = tmp_path / "bomb.npz"
    path.write_bytes(build(members))
    assert path.stat().st_size < 8 * MB
    tracemalloc.start()
    try:
        with pytest.raises(err) as info:
            load_model(path, cache=False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    if key is not None:
        assert info.value.key == key
    assert peak < 4 * MB, f"{name}: {peak / MB:.1f} MB traced"  # measured: 0.07-0.85 MB


def test_zip_bombs_rss_stays_under_100_mb_in_a_fresh_process(tmp_path, members):
    """The issue's measure: peak RSS above the process baseline (a subprocess, so nothing else counts)."""
    paths = []
    for i, (build, _, _) in enumerate(BOMBS.values()):
        p = tmp_path / f"bomb{i}.npz"
        p.write_bytes(build(members))
        paths.append(str(p))
    script = textwrap.dedent(
        """
        import resource, sys
        from atlas_addon.core import load_model, ModelFormatError
        base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        for p in sys.argv[1:]:
            try:
                load_model(p, cache=False)
                raise SystemExit("loaded " + p)
            except ModelFormatError:
                pass
        print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) * 1024)
        """
    )
    res = subprocess.run([sys.executable, "-c", script, *paths], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    grown = int(res.stdout.strip())
    assert grown < PEAK_LIMIT, f"peak RSS grew {grown / MB:.1f} MB"
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss > 0


# ------------------------------------------------------------------------------------------------
# container features and structure
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", [zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA])
def test_lzma_and_bzip2_members_are_refused(tmp_path, members, method):
    """The format allows stored and deflate only: every reader (numpy, Blender's Python, a C++
    reader with zlib) can read those; LZMA/bzip2 need optional libraries."""
    path = tmp_path / "other.npz"
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    with pytest.raises(E.UnsupportedArchiveError, match="compression method"):
        load_model(path, cache=False)


def test_encrypted_member_is_refused(tmp_path, members):
    entries = entries_of(members, overrides={"template.npy": {"flags": 1}})
    err = refused(tmp_path, craft_zip(entries), E.UnsupportedArchiveError)
    assert err.key == "template"


def test_duplicate_member_is_refused(tmp_path, members):
    entries = entries_of(members)
    entries.append(next(dict(e) for e in entries if e["name"] == "faces.npy"))
    err = refused(tmp_path, craft_zip(entries), E.UnexpectedKeyError)
    assert err.key == "faces" and "twice" in err.problem


@pytest.mark.parametrize("name", ["sub/", "sub/template.npy", "../template.npy", "notes.txt", "lod_x_faces.npy"])
def test_member_names_outside_the_format_are_refused(tmp_path, members, name):
    entries = entries_of(members)
    entries.append(dict(name=name, data=deflate(b"x"), size=1, crc=zlib.crc32(b"x")))
    refused(tmp_path, craft_zip(entries), E.UnexpectedKeyError)


def test_crc_mismatch_is_refused(tmp_path, members):
    entries = entries_of(members, 0)
    e = next(e for e in entries if e["name"] == "joint_offsets.npy")
    e["crc"] ^= 1
    err = refused(tmp_path, craft_zip(entries), E.NotAZipError)
    assert err.key == "joint_offsets" and "CRC" in err.problem


def test_local_header_must_agree_with_the_directory(tmp_path, members):
    def tamper(name, f):
        if name == "faces.npy":
            f["usize"] += 1
        return f

    refused(tmp_path, craft_zip(entries_of(members), tamper=tamper), E.NotAZipError)


def test_overlapping_members_are_refused(tmp_path, members):
    """The "overlapping files" bomb: two directory entries pointing at the same data."""
    entries = entries_of(members)
    state = {}

    def tamper(name, f):
        if name == "faces.npy":
            state["offset"] = f["offset"]
        if name == "joint_mirror.npy" and "offset" in state:
            f["offset"] = state["offset"]
        return f

    refused(tmp_path, craft_zip(entries, tamper=tamper), E.NotAZipError)


def test_truncated_and_trailing_data(tmp_path, members):
    data = craft_zip(entries_of(members))
    refused(tmp_path, data[: len(data) // 2], E.NotAZipError)
    refused(tmp_path, data + b"junk after the end record", E.NotAZipError)
    refused(tmp_path, b"", E.NotAZipError)


def test_stored_size_mismatch_and_short_stream(tmp_path, members):
    entries = entries_of(members, 0)
    e = next(e for e in entries if e["name"] == "template.npy")
    e["size"] += 4
    refused(tmp_path, craft_zip(entries), E.NotAZipError)
    entries = entries_of(members)
    e = next(e for e in entries if e["name"] == "template.npy")
    e["data"] = e["data"][: len(e["data"]) // 2]  # deflate stream cut short
    refused(tmp_path, craft_zip(entries), E.NotAZipError)


# ------------------------------------------------------------------------------------------------
# .npy headers
# ------------------------------------------------------------------------------------------------


def with_member(members, name, raw):
    m = dict(members)
    m[name] = raw
    return m


@pytest.mark.parametrize(
    "raw, err",
    [
        (b"not an npy at all", E.NpyHeaderError),
        (b"\x93NUMPY\x09\x00" + b"\x10\x00" + b"{}".ljust(16), E.NpyHeaderError),  # unknown version
        (b"\x93NUMPY\x01\x00\xff\xff" + b" " * 20, E.NpyHeaderError),  # header longer than the member
        (b"\x93NUMPY\x02\x00" + struct.pack("<I", 1 << 30), E.NpyHeaderError),  # absurd header length
        (b"\x93NUMPY\x01\x00\x10\x00" + b"[1, 2, 3]".ljust(16), E.NpyHeaderError),  # not a dict
        (b"\x93NUMPY\x01\x00\x20\x00" + b"{'descr': '<f4'}".ljust(32), E.NpyHeaderError),  # fields missing
        (b"\x93NUMPY\x01\x00\x40\x00" + b"{'descr':'<f4','fortran_order':0,'shape':(2,)}".ljust(64), E.NpyHeaderError),
        (
            b"\x93NUMPY\x01\x00\x40\x00" + b"{'descr':'<f4','fortran_order':False,'shape':(-2,)}".ljust(64),
            E.NpyHeaderError,
        ),
        (
            b"\x93NUMPY\x01\x00\x40\x00" + b"{'descr':'|O','fortran_order':False,'shape':(1,)}".ljust(64),
            E.PickledDataError,
        ),
        (
            b"\x93NUMPY\x01\x00\x50\x00" + b"{'descr':[('a','<f4')],'fortran_order':False,'shape':(1,)}".ljust(80),
            E.DTypeMismatchError,
        ),
        (
            b"\x93NUMPY\x01\x00\x40\x00" + b"{'descr':'<q9','fortran_order':False,'shape':(1,)}".ljust(64),
            E.NpyHeaderError,
        ),
        (npy_header("<f4", (1632, 3)) + b"\0" * 12, E.NpyHeaderError),  # shape disagrees with the size
        (b"\x93NUMPY\x01\x00\x40\x00" + b"(" * 64, E.NpyHeaderError),
    ],
)
def test_malformed_npy_headers(tmp_path, members, raw, err):
    e = refused(tmp_path, craft_zip(entries_of(with_member(members, "template.npy", raw))), err)
    assert e.key == "template"


def test_metadata_with_invalid_code_points(tmp_path, members):
    """A UTF-32 code point beyond U+10FFFF made numpy raise SystemError."""
    head = npy_header("<U4", ())
    refused(
        tmp_path,
        craft_zip(entries_of(with_member(members, "metadata.npy", head + b"\xff\xff\xff\xff" * 4))),
        E.MetadataError,
    )


def test_oversized_metadata_is_refused_before_inflating(tmp_path, members):
    n = (64 * MB) // 4
    head = npy_header(f"<U{n}", ())
    entries = entries_of(members)
    for e in entries:
        if e["name"] == "metadata.npy":
            e.update(data=zero_stream(64, head), size=len(head) + 64 * MB, crc=0)
    err = refused(tmp_path, craft_zip(entries), E.SizeLimitError)
    assert err.key == "metadata"


def test_size_limits_come_from_the_headers_alone(members):
    """Per-symbol bounds are checked on (dtype, shape) without any data (check_layout)."""
    import json

    meta = json.loads(str(np.load(io.BytesIO(members["metadata.npy"]))[()]))
    shapes = {k[:-4]: (a.dtype, a.shape) for k, a in ((k, np.load(io.BytesIO(v))) for k, v in members.items())}
    big = dict(shapes)
    V = fmt.SIZE_LIMITS["V"] + 1
    for key, spec in fmt.key_specs(meta).items():
        if key in big and "V" in spec.shape:
            big[key] = (big[key][0], tuple(V if s == "V" else n for s, n in zip(spec.shape, big[key][1])))
    with pytest.raises(E.SizeLimitError) as info:
        fmt.check_layout(big, meta)
    assert info.value.key == "template"
    fmt.check_layout(shapes, meta)  # the real shapes pass


def test_reader_returns_exactly_what_numpy_reads(tmp_path):
    """The strict reader is not a different reading: every member equals numpy's own np.load,
    dtype, shape and bytes, on the committed default body (when built) and the test model."""
    path = tmp_path / "t.npz"
    make_test_model().save(path)
    paths = [path]
    default = ROOT / "atlas_addon" / "data" / "atlas_default.npz"
    if default.is_file():
        paths.append(default)
    for p in paths:
        ours = fmt.read_npz(p)
        with np.load(p, allow_pickle=False) as theirs:
            assert sorted(ours) == sorted(theirs.files)
            for key in theirs.files:
                a, b = ours[key], theirs[key]
                assert a.dtype == b.dtype and a.shape == b.shape, key
                assert a.tobytes() == b.tobytes(), key


def test_path_with_a_nul_byte_is_a_typed_error(tmp_path):
    with pytest.raises(E.FileReadError):
        load_model(str(tmp_path / "a\x00b.npz"))
    with pytest.raises(E.FileReadError):
        load_model(str(tmp_path / "a\x00b.npz"), cache=False)


def test_streamed_archive_with_data_descriptors_loads(tmp_path, members):
    """zipfile writing to a non-seekable stream uses data descriptors (flag bit 3, local sizes 0)."""

    class Stream(io.RawIOBase):
        def __init__(self):
            self.buf = io.BytesIO()

        def writable(self):
            return True

        def write(self, b):
            return self.buf.write(b)

    out = Stream()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, raw in members.items():
            zf.writestr(name, raw)
    data = out.buf.getvalue()
    assert struct.unpack_from("<H", data, 6)[0] & 0x8  # really a data descriptor
    assert load_bytes(tmp_path, data).num_joints == 18
