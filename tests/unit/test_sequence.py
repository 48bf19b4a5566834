"""core/sequence.py: the parameter-sequence format (npz / JSON), exact float32 round trips, validation."""

import io
import json
import zipfile

import numpy as np
import pytest

from atlas_addon.core import Params
from atlas_addon.core import rigplan as rp
from atlas_addon.core.errors import AtlasError, SequenceFormatError, SequenceModelMismatchError
from atlas_addon.core.sequence import FIELDS, ParamsSequence, float32_text
from atlas_addon.core.testing import make_test_model


@pytest.fixture(scope="module")
def model():
    return make_test_model()


def _frames(model, n=4, seed=0):
    rng = np.random.default_rng(seed)
    ident = Params(shape=rng.normal(0, 1, model.num_shape), skeleton=rng.normal(0, 1, model.num_skeleton))
    out = []
    for _ in range(n):
        p = ident.copy()
        p.expression = rng.uniform(0, 1, model.num_expression)
        p.pose = rng.normal(0, 0.4, (model.num_joints, 3))
        p.global_translation = rng.normal(0, 1, 3)
        out.append(p)
    return out


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_round_trip_is_exact(model, tmp_path, suffix):
    seq = ParamsSequence.from_frames(_frames(model), model, 24.0, frame_start=7, extra={"note": "test"})
    assert seq.is_animated("pose") and seq.is_animated("expression") and seq.is_animated("global_translation")
    assert not seq.is_animated("shape") and seq.fields["shape"].shape == (model.num_shape,)
    assert not seq.is_animated("global_rotation") and not seq.fields["global_rotation"].any()
    assert seq.model_fingerprint == rp.rig_fingerprint(model) and seq.frame_end == 10
    path = seq.save(tmp_path / f"s{suffix}")
    back = ParamsSequence.load(path)
    assert back.num_frames == 4 and back.fps == 24.0 and back.frame_start == 7 and back.extra == {"note": "test"}
    assert back.joint_names == model.joint_names and back.model_name == model.name
    assert set(back.fields) == set(FIELDS)
    for k, v in seq.fields.items():
        assert back.fields[k].dtype == np.float32
        np.testing.assert_array_equal(back.fields[k], v)
    back.check_model(model)
    p2 = back.frame(2)
    np.testing.assert_array_equal(p2.pose, seq.fields["pose"][2].astype(np.float64))
    # writing it again gives the same file (deterministic writer)
    again = back.save(tmp_path / f"again{suffix}")
    if suffix == ".json":
        assert again.read_text() == path.read_text()
    else:
        assert again.read_bytes() == path.read_bytes()


def test_json_is_readable_and_shortest(model, tmp_path):
    seq = ParamsSequence(num_frames=2, fps=30, fields={"global_translation": [[0.1, 0, 1], [0.2, 0, 1]]})
    seq.save(tmp_path / "t.json")
    doc = json.loads((tmp_path / "t.json").read_text())
    assert (
        doc["format"] == "atlas-params-sequence" and doc["version"] == 1 and doc["animated"] == ["global_translation"]
    )
    assert doc["fields"]["global_translation"][0] == [0.1, 0.0, 1.0]  # float32 written with the shortest decimals
    assert float32_text(np.float32(1 / 3)) == "0.33333334"
    # absent fields stay absent: frame() takes them from the base
    base = Params(shape=[2.0])
    assert ParamsSequence.load(tmp_path / "t.json").frame(1, base).shape.tolist() == [2.0]


def test_model_checks(model, tmp_path):
    seq = ParamsSequence.from_frames(_frames(model, 2), model, 30.0)
    other = make_test_model(num_shape=3)
    with pytest.raises(SequenceModelMismatchError, match=r"fingerprint|written for model"):
        seq.check_model(other)
    with pytest.raises(SequenceModelMismatchError, match="shape"):
        seq.check_model(other, allow_other_model=True)  # sizes still have to fit
    bad = ParamsSequence(num_frames=2, fps=30, fields={"pose": np.zeros((2, 17, 3))}, joint_names=[])
    with pytest.raises(SequenceModelMismatchError, match=r"17 joints per frame, model .* has 18"):
        bad.check_model(model)
    named = ParamsSequence(num_frames=1, fps=30, fields={"pose": np.zeros((18, 3))}, joint_names=["x"] * 3)
    with pytest.raises(SequenceModelMismatchError, match="3 joints"):
        named.check_model(model)
    assert issubclass(SequenceModelMismatchError, AtlasError)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        (dict(num_frames=0, fields={"pose": np.zeros((18, 3))}), "num_frames"),
        (dict(num_frames=2, fps=-1, fields={"pose": np.zeros((18, 3))}), "fps"),
        (dict(num_frames=2, fps=float("nan"), fields={"pose": np.zeros((18, 3))}), "fps"),
        (dict(num_frames=2, frame_start=1.5, fields={"pose": np.zeros((18, 3))}), "frame_start"),
        (dict(num_frames=2, fields={}), "at least one field"),
        (dict(num_frames=2, fields={"height": np.zeros(3)}), "unknown field"),
        (dict(num_frames=2, fields={"pose": np.zeros((3, 18, 3))}), "has 3 frames"),
        (dict(num_frames=2, fields={"pose": np.zeros((2, 18, 4))}), "3 Euler angles"),
        (dict(num_frames=2, fields={"shape": np.zeros((2, 2, 2))}), "dimensions"),
        (dict(num_frames=2, fields={"global_translation": np.zeros((2, 2))}), "3 entries"),
        (dict(num_frames=1, fields={"shape": [np.nan]}), "NaN"),
    ],
)
def test_structure_errors(kwargs, needle):
    with pytest.raises(SequenceFormatError, match=needle):
        ParamsSequence(**kwargs)


def _npz(path, members):
    with zipfile.ZipFile(path, "w") as zf:
        for k, v in members.items():
            buf = io.BytesIO()
            np.save(buf, v, allow_pickle=True)
            zf.writestr(f"{k}.npy", buf.getvalue())
    return path


def test_bad_files(model, tmp_path):
    good = ParamsSequence.from_frames(_frames(model, 2), model, 30.0)
    head = json.dumps(good._header())
    cases = {
        "empty.npz": b"",
        "text.npz": b"hello",
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(SequenceFormatError):
            ParamsSequence.load(tmp_path / name)
    with pytest.raises(SequenceFormatError, match="no such file"):
        ParamsSequence.load(tmp_path / "missing.npz")
    p = _npz(tmp_path / "pickled.npz", {"metadata": np.array(head), "pose": np.array([object()], dtype=object)})
    with pytest.raises(SequenceFormatError, match=r"pickled|refused"):
        ParamsSequence.load(p)
    p = _npz(tmp_path / "nometa.npz", {"pose": np.zeros((2, 18, 3), np.float32)})
    with pytest.raises(SequenceFormatError, match="metadata"):
        ParamsSequence.load(p)
    p = _npz(tmp_path / "extra.npz", {"metadata": np.array(head), "weights": np.zeros(3)})
    with pytest.raises(SequenceFormatError, match="weights: unknown field"):
        ParamsSequence.load(p)
    wrong = json.loads(head)
    wrong["format"] = "something-else"
    p = _npz(tmp_path / "fmt.npz", {"metadata": np.array(json.dumps(wrong)), "pose": np.zeros((2, 18, 3))})
    with pytest.raises(SequenceFormatError, match="format"):
        ParamsSequence.load(p)
    # truncated archive
    good.save(tmp_path / "ok.npz")
    raw = (tmp_path / "ok.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(SequenceFormatError):
        ParamsSequence.load(tmp_path / "cut.npz")
    # JSON problems
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SequenceFormatError, match="not valid JSON"):
        ParamsSequence.load(tmp_path / "bad.json")
    doc = json.loads(head)
    doc["fields"] = {"pose": [[0, 1], [2]]}
    (tmp_path / "ragged.json").write_text(json.dumps(doc))
    with pytest.raises(SequenceFormatError, match="rectangular"):
        ParamsSequence.load(tmp_path / "ragged.json")
    doc["fields"] = {"pose": np.zeros((2, 18, 3)).tolist()}
    doc["animated"] = ["shape"]
    (tmp_path / "decl.json").write_text(json.dumps(doc))
    with pytest.raises(SequenceFormatError, match="animated"):
        ParamsSequence.load(tmp_path / "decl.json")
    with pytest.raises(SequenceFormatError, match="file type"):
        good.save(tmp_path / "s.txt")
