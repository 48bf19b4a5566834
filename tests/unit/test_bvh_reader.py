"""core/bvh.py: the strict BVH reader (typed errors naming the line) and its forward kinematics."""

import numpy as np
import pytest

from atlas_addon.core import bvh as B
from atlas_addon.core.errors import AtlasError, BvhFormatError
from atlas_addon.core.rotation import euler_xyz_to_matrix

GOOD = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tJOINT Head
\t\t{
\t\t\tOFFSET 0 20 1
\t\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 5 0
\t\t\t}
\t\t}
\t}
\tJOINT Left Leg
\t{
\t\tOFFSET 5 -2 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -40 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.033333
1 90 2 0 0 0 0 0 0 0 0 0 0 0 0
1 91 2 30 0 0 0 45 0 10 20 30 0 0 0
1 92 2 0 90 0 0 0 0 0 0 0 -20 0 5
"""


def _write(tmp_path, text, name="t.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_reads_hierarchy_and_motion(tmp_path):
    b = B.read_bvh(_write(tmp_path, GOOD))
    assert b.names == ["Hips", "Spine", "Head", "Left_Leg"]  # spaces joined like Blender's importer
    assert b.parents.tolist() == [-1, 0, 1, 0]
    assert b.num_frames == 3 and b.num_channels == 15
    assert b.joints[0].rotation_order == "ZXY" and b.joints[2].rotation_order == "XYZ"
    assert b.fps == pytest.approx(30.0003, abs=1e-4)  # 6-decimal Frame Time
    np.testing.assert_allclose(b.rest_positions[2], [0, 30, 1])
    np.testing.assert_allclose(b.end_site_position(2), [0, 35, 1])
    assert b.end_site_position(1) is None and not b.warnings


def test_forward_kinematics_channel_order_and_absolute_positions(tmp_path):
    b = B.read_bvh(_write(tmp_path, GOOD))
    rot, pos = B.bvh_forward(b)
    # frame 2: root Z 30°, spine X 45° (listed Z X Y -> R = Rz Rx Ry), head X10 Y20 Z30 (R = Rx Ry Rz)
    rz = euler_xyz_to_matrix([0, 0, np.radians(30)])
    rx = euler_xyz_to_matrix([np.radians(45), 0, 0])
    np.testing.assert_allclose(rot[1, 0], rz, atol=1e-12)
    np.testing.assert_allclose(rot[1, 1], rz @ rx, atol=1e-12)
    head = (
        euler_xyz_to_matrix([np.radians(10), 0, 0])
        @ euler_xyz_to_matrix([0, np.radians(20), 0])
        @ euler_xyz_to_matrix([0, 0, np.radians(30)])
    )
    np.testing.assert_allclose(rot[1, 2], rz @ rx @ head, atol=1e-12)
    # position channels are the absolute root position (they replace the OFFSET, never add to it)
    np.testing.assert_allclose(pos[:, 0], [[1, 90, 2], [1, 91, 2], [1, 92, 2]])
    np.testing.assert_allclose(pos[1, 1], pos[1, 0] + rz @ [0, 10, 0], atol=1e-12)
    # a rotation keeps every bone length
    for f in range(3):
        assert np.linalg.norm(pos[f, 2] - pos[f, 1]) == pytest.approx(np.linalg.norm([0, 20, 1]))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("   \n\n", "empty"),
        ("HELLO\nworld\n", "not a BVH file"),
        (GOOD.replace("Frames: 3", "Frames: 5"), "truncated: the header announces 5 frames but the file has 3"),
        (GOOD[: GOOD.index("MOTION")], "truncated"),
        (GOOD[: GOOD.index("JOINT Head")], "unexpected end of file"),
        (GOOD.replace("Frames: 3", "Frames: 0"), "no motion"),
        (GOOD.replace("Frame Time: 0.033333", "Frame Time: 0"), "must be positive"),
        (GOOD.replace("Frame Time: 0.033333", "Frame Time: fast"), "not a number"),
        (GOOD.replace("Xrotation Yrotation Zrotation", "Xrotation Wrotation Zrotation"), "unknown channel"),
        (GOOD.replace("CHANNELS 3 Xrotation Yrotation Zrotation", "CHANNELS 4 Xrotation Yrotation Zrotation"), "count"),
        (GOOD.replace("OFFSET 0 20 1", "OFFSET 0 twenty 1"), "not a number"),
        (GOOD.replace("OFFSET 0 20 1", "OFFSET 0 nan 1"), "not finite"),
        (GOOD.replace("1 92 2 0 90 0 0 0 0 0 0 0 -20 0 5", "1 92 2 0 90 0 0 0 0 0 0 0 -20 0"), "a frame has 14 values"),
        (GOOD.replace("1 92 2 0 90", "1 92 2 0 inf"), "not finite"),
        (GOOD.replace("1 92 2 0 90", "1 92 2 0 x"), "not a number"),
        (GOOD.replace("MOTION", "}\nMOTION"), "unbalanced"),
        (GOOD.replace("\t\t}\n\t}\n\tJOINT Left", "\t\t}\n\tJOINT Left", 1), "MOTION before joint"),
    ],
)
def test_bad_files_raise_typed_errors(tmp_path, text, needle):
    p = _write(tmp_path, text)
    with pytest.raises(BvhFormatError) as ei:
        B.read_bvh(p)
    assert needle in str(ei.value) and isinstance(ei.value, AtlasError)
    assert str(p) in str(ei.value)


def test_error_names_the_line(tmp_path):
    bad = GOOD.replace("1 91 2 30", "1 91 x 30")
    with pytest.raises(BvhFormatError) as ei:
        B.read_bvh(_write(tmp_path, bad))
    assert ei.value.line == bad.splitlines().index(next(ln for ln in bad.splitlines() if "1 91 x" in ln)) + 1


def test_missing_binary_and_oversized_files(tmp_path):
    with pytest.raises(BvhFormatError, match="no such file"):
        B.read_bvh(tmp_path / "nope.bvh")
    p = tmp_path / "bin.bvh"
    p.write_bytes(b"HIERARCHY\x00\x01\x02")
    with pytest.raises(BvhFormatError, match="binary"):
        B.read_bvh(p)
    with pytest.raises(BvhFormatError, match="MiB"):
        B.read_bvh(_write(tmp_path, GOOD), max_bytes=100)


def test_duplicates_renamed_and_extra_lines_reported(tmp_path):
    text = GOOD.replace("JOINT Head", "JOINT Spine") + "0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n"
    b = B.read_bvh(_write(tmp_path, text))
    assert b.names[2] == "Spine.001" and b.num_frames == 3
    assert any("renamed" in w for w in b.warnings) and any("ignored" in w for w in b.warnings)


def test_crlf_and_latin1(tmp_path):
    p = tmp_path / "win.bvh"
    p.write_bytes(GOOD.replace("Left Leg", "Bein\xe4").replace("\n", "\r\n").encode("latin-1"))
    b = B.read_bvh(p)
    assert b.names[3] == "Bein\xe4" and b.num_frames == 3
