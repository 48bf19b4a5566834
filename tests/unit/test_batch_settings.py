"""headless/batch.py refuses bad settings up front (exit status 2, a message, no output folder), before any
Blender work: careless options used to run "ok" items that wrote nothing, fail every item alike with a raw
ValueError, write the batch into the current directory, or stop in a traceback."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from headless import batch  # noqa: E402


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--formats", ","], "names no format"),
        (["--formats", ""], "names no format"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--resolution", "0"], "--resolution must be"),
        (["--resolution", "100000"], "--resolution must be"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "b"
    with pytest.raises(SystemExit) as exc:
        batch.main(["--out", str(out), "--count", "1", *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_empty_out_is_refused(capsys):
    with pytest.raises(SystemExit) as exc:
        batch.main(["--out", "", "--count", "1"])
    assert exc.value.code == 2 and "--out is empty" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--motion", "/nonexistent/walk.bvh"], "--motion /nonexistent/walk.bvh: no such file"),
        (["--map", "nope"], "unknown joint map 'nope'"),
    ],
)
def test_bad_motion_settings_exit_2_before_any_item(tmp_path, capsys, args, message):
    out = tmp_path / "b"
    assert batch.main(["--out", str(out), "--count", "2", *args]) == 2
    assert message in capsys.readouterr().out
    assert not out.exists()


def test_bad_ray_address_is_a_message_not_a_traceback(tmp_path, capsys):
    pytest.importorskip("ray")
    assert batch.main(["--out", str(tmp_path / "b"), "--count", "1", "--ray", "bogus://nowhere"]) == 2
    assert "--ray bogus://nowhere: cannot start or join Ray" in capsys.readouterr().out


def test_presets_of_a_model_without_presets_exit_2(tmp_path, capsys):
    from atlas_addon.core.model import Model
    from atlas_addon.core.testing import make_test_model

    full = make_test_model()
    arrays = {k: v for k, v in full.arrays.items() if not k.startswith("preset_")}
    meta = {k: v for k, v in full.metadata.items() if k != "preset_names"}
    path = tmp_path / "nopresets.npz"
    Model.from_arrays(arrays, meta).save(path)
    out = tmp_path / "b"
    assert batch.main(["--out", str(out), "--count", "2", "--model", str(path), "--identities", "presets"]) == 2
    assert "has no presets" in capsys.readouterr().out and not out.exists()
