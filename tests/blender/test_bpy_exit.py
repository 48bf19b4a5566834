"""atlas_addon.bpy_exit: a bpy-module process ends with the right status and none of its output lost.

Each case runs in a fresh subprocess of this interpreter (the bpy module of the running venv), with
the add-on registered, which is what makes bpy 4.2 segfault and bpy 4.5 hang at a normal exit (the
test matrix runs these on 4.2, 4.5 and 5.0). TMPDIR points at a private folder so Blender's
per-session temp directory can be checked for removal.
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PRELUDE = """
import atexit, ctypes, sys
import bpy
import atlas_addon
from atlas_addon import bpy_exit
atlas_addon.register()
print("TEMPDIR=" + bpy.app.tempdir)
atexit.register(lambda: print("ATEXIT-RAN"))
sys.stdout.write("x" * 200_000 + "\\n")   # a pipe is block-buffered: this sits in Python's buffer
sys.stderr.write("ERR-MARK\\n")
ctypes.CDLL(None).printf(b"C-STDIO-MARK\\n")  # C stdio (as Blender's printf), also buffered
print("END-MARK")
"""


def _run(body: str, tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    script = tmp_path / "job.py"
    script.write_text(PRELUDE + textwrap.dedent(body))
    temp = tmp_path / "tmp"
    temp.mkdir(exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT), TMPDIR=str(temp))
    return subprocess.run(
        [sys.executable, str(script), *args], capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path
    )


def _assert_clean(proc: subprocess.CompletedProcess, tmp_path: Path) -> None:
    out = proc.stdout
    assert "x" * 200_000 in out and "END-MARK" in out and "C-STDIO-MARK" in out, out[-500:]
    assert "ATEXIT-RAN" in out  # the interpreter's atexit callbacks still run
    assert "ERR-MARK" in proc.stderr
    tempdir = next(line.split("=", 1)[1] for line in out.splitlines() if line.startswith("TEMPDIR="))
    assert tempdir.startswith(str(tmp_path / "tmp")), tempdir
    assert not Path(tempdir).exists(), "Blender's session temp directory was left behind"


@pytest.mark.parametrize(("status", "expected"), [(0, 0), (3, 3), (None, 0), (True, 1), (256, 1), (-1, 1)])
def test_exit_status_propagated_and_output_flushed(tmp_path, status, expected):
    proc = _run(f"bpy_exit.exit_process({status!r})\nprint('NOT-REACHED')\n", tmp_path)
    assert proc.returncode == expected, (proc.returncode, proc.stderr[-2000:])
    assert "NOT-REACHED" not in proc.stdout
    _assert_clean(proc, tmp_path)


def test_message_status_goes_to_stderr(tmp_path):
    proc = _run("bpy_exit.exit_process('job failed: no model')\n", tmp_path)
    assert proc.returncode == 1 and "job failed: no model" in proc.stderr
    _assert_clean(proc, tmp_path)


@pytest.mark.parametrize(
    ("main", "expected", "in_stderr"),
    [
        ("return 0", 0, ""),
        ("return 4", 4, ""),
        ("raise SystemExit(2)", 2, ""),
        ("raise ValueError('boom in main')", 1, "ValueError: boom in main"),
        ("sys.exit('usage: job.py ARGS')", 1, "usage: job.py ARGS"),
    ],
)
def test_run_and_exit(tmp_path, main, expected, in_stderr):
    proc = _run(f"def main():\n    {main}\nbpy_exit.run_and_exit(main)\n", tmp_path)
    assert proc.returncode == expected, proc.stderr[-2000:]
    assert in_stderr in proc.stderr
    _assert_clean(proc, tmp_path)


def test_unregistered_addon_and_handlers_still_exit(tmp_path):
    """Unregistering first is not required, but must not break the exit either."""
    proc = _run("atlas_addon.unregister()\nbpy_exit.exit_process(5)\n", tmp_path)
    assert proc.returncode == 5
    _assert_clean(proc, tmp_path)


TESTS = """
import bpy
import atlas_addon

atlas_addon.register()


def test_pass():
    assert bpy.app.version >= (4, 2, 0)


def test_fail():
    assert {fail}
"""


@pytest.mark.parametrize(("fail", "expected", "summary"), [("False", 1, "1 failed, 1 passed"), ("True", 0, "2 passed")])
def test_pytest_process_exit(tmp_path, fail, expected, summary):
    """The pytest plugin keeps pytest's own status and its summary line (a failing run stays red)."""
    (tmp_path / "test_in_bpy.py").write_text(TESTS.format(fail=fail))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "tests.bpy_exit_plugin",
            "-p",
            "no:cacheprovider",
            "--rootdir",
            str(tmp_path),
            str(tmp_path / "test_in_bpy.py"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == expected, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert summary in proc.stdout.strip().splitlines()[-1]
