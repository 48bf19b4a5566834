"""headless/batch.py: deterministic, shardable (the union of shards = one run), resumable after a
kill, keeps going past failing items; Ray tasks when ray is installed (optional dependency)."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from atlas_addon.core import load_model
from atlas_addon.core.motion_testing import tposed_source

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "headless" / "batch.py"
DETERMINISTIC = ("usd", "glb", "fbx", "png", "npz")


def _cmd(out, model, *extra):
    return [sys.executable, str(SCRIPT), "--out", str(out), "--model", model, "--resolution", "48", *extra]


def _run(out, model, *extra, timeout=300):
    return subprocess.run(_cmd(out, model, *extra), capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _items(out):
    doc = json.loads((out / "manifest.json").read_text())
    return doc, [{k: v for k, v in r.items() if k != "timings_s"} for r in doc["items"]]


def _same_files(a, b, items):
    for rec in items:
        for fmt, f in rec["files"].items():
            fa, fb = a / f["path"], b / f["path"]
            assert fa.stat().st_size == fb.stat().st_size == f["bytes"]
            if fmt in DETERMINISTIC:
                assert fa.read_bytes() == fb.read_bytes(), f["path"]


def test_sharded_workers_equal_one_run(tmp_path, test_model_path):
    args = ("--count", "3", "--formats", "usd,glb,fbx,png,npz", "--seed", "5")
    one = _run(tmp_path / "one", test_model_path, *args)
    assert one.returncode == 0, one.stdout + one.stderr
    assert "[atlas] item 000002 (3/3) ok" in one.stdout
    two = _run(tmp_path / "two", test_model_path, *args, "--workers", "2")  # shards 0/2 and 1/2, then merged
    assert two.returncode == 0, two.stdout + two.stderr
    doc1, items1 = _items(tmp_path / "one")
    doc2, items2 = _items(tmp_path / "two")
    assert items1 == items2 and doc1["batch"] == doc2["batch"] and doc1["summary"] == doc2["summary"]
    assert [w["shard"] for w in doc2["run"]["workers"]] == ["0/2", "1/2"]
    assert all(w["peak_rss_mb"] > 50 for w in doc2["run"]["workers"])
    _same_files(tmp_path / "one", tmp_path / "two", items1)
    rec = items1[1]
    assert rec["identity"]["kind"] == "random" and rec["status"] == "ok" and set(rec["files"]) == set(DETERMINISTIC)
    model = load_model(test_model_path)
    assert len(rec["params"]["shape"]) == model.num_shape and rec["measurements_cm"]["height"] > 50
    # an explicit job-array shard writes its own manifest with its items only
    shard = _run(tmp_path / "one", test_model_path, *args, "--shard", "1/2")
    assert shard.returncode == 0 and "resumed: 1 finished items skipped" in shard.stdout
    part = json.loads((tmp_path / "one" / "manifest.shard-1-of-2.json").read_text())
    assert [r["index"] for r in part["items"]] == [1]


def test_killed_run_resumes_without_redoing_items(tmp_path, test_model_path):
    out = tmp_path / "b"
    args = ("--count", "6", "--formats", "usd,npz")
    proc = subprocess.Popen(_cmd(out, test_model_path, *args), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("items/*/item.json"))) < 2:
        time.sleep(0.02)
    proc.kill()
    proc.wait()
    done = {p: (p.stat().st_mtime_ns, p.read_text()) for p in out.glob("items/*/item.json")}
    assert done, "no item finished before the kill"
    assert not (out / "manifest.json").exists() or len(done) == 6
    again = _run(out, test_model_path, *args)
    assert again.returncode == 0, again.stdout + again.stderr
    if len(done) < 6:
        assert f"resumed: {len(done)} finished items skipped" in again.stdout
    for p, (mtime, text) in done.items():  # finished items were not redone
        assert p.stat().st_mtime_ns == mtime and p.read_text() == text
    doc, items = _items(out)
    assert [r["index"] for r in items] == list(range(6)) and doc["summary"]["ok"] == 6
    # same settings again: nothing to do; other settings in the same folder: refused
    assert "resumed: 6 finished items skipped" in _run(out, test_model_path, *args).stdout
    other = _run(out, test_model_path, "--count", "7", "--formats", "usd,npz")
    assert other.returncode == 2 and "holds another batch" in other.stdout


def test_failing_items_are_reported_and_bad_outputs_refused(tmp_path, test_model_path):
    model = load_model(test_model_path)
    tposed_source(model, tmp_path / "walk.bvh", frames=4)
    text = (tmp_path / "walk.bvh").read_text()
    (tmp_path / "broken.bvh").write_text(text[: len(text) // 2])
    motions = ("--motion", str(tmp_path / "walk.bvh"), "--motion", str(tmp_path / "broken.bvh"))
    res = _run(tmp_path / "m", test_model_path, "--count", "1", "--formats", "usd", *motions)
    assert res.returncode == 1, res.stdout + res.stderr
    doc, items = _items(tmp_path / "m")
    assert doc["summary"] == {"items": 2, "ok": 1, "failed": ["000001"]}
    assert items[0]["motion"]["kind"] == "bvh" and items[0]["motion"]["map"] == "cmu"
    assert items[0]["motion"]["frames"][0] == 1 and items[0]["motion"]["baked_corrective_keys"] >= 1
    assert items[1]["status"] == "error" and "BvhFormatError" in items[1]["error"] and "truncated" in items[1]["error"]
    (tmp_path / "file").write_text("x")
    bad = _run(tmp_path / "file" / "out", test_model_path, "--count", "1")
    assert bad.returncode == 2 and "cannot write to the output folder" in bad.stdout


def test_ray_tasks_equal_one_run(tmp_path, test_model_path):
    pytest.importorskip("ray", reason="ray is an optional dependency (pip install 'ray==2.61.0')")
    args = ("--count", "2", "--formats", "usd,npz")
    one = _run(tmp_path / "one", test_model_path, *args)
    assert one.returncode == 0, one.stdout + one.stderr
    ray = _run(tmp_path / "ray", test_model_path, *args, "--workers", "2", "--ray", "local", timeout=600)
    assert ray.returncode == 0, ray.stdout + ray.stderr
    assert "ray: 2 tasks" in ray.stdout
    assert _items(tmp_path / "one")[1] == _items(tmp_path / "ray")[1]
    assert _items(tmp_path / "ray")[0]["run"]["mode"] == "ray"
