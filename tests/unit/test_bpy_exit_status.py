"""atlas_addon.bpy_exit without Blender: the status mapping and the plain-Python path (SystemExit)."""

import subprocess
import sys
import types
from pathlib import Path

import pytest

from atlas_addon import bpy_exit

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("value", "status"),
    [(None, 0), (0, 0), (2, 2), (255, 255), (256, 1), (512, 1), (-1, 1), (True, 1), (False, 0), ("msg", 1), (2.0, 1)],
)
def test_exit_status_never_masks_a_failure(value, status):
    assert bpy_exit.exit_status(value) == status


def test_is_bpy_module(monkeypatch):
    monkeypatch.setitem(sys.modules, "bpy", types.SimpleNamespace(app=types.SimpleNamespace(binary_path="")))
    assert bpy_exit.is_bpy_module()
    monkeypatch.setitem(sys.modules, "bpy", types.SimpleNamespace(app=types.SimpleNamespace(binary_path="/b/blender")))
    assert not bpy_exit.is_bpy_module()  # inside a Blender executable: its own shutdown works
    monkeypatch.delitem(sys.modules, "bpy")
    assert not bpy_exit.is_bpy_module()


def test_plain_python_raises_system_exit(monkeypatch):
    monkeypatch.delitem(sys.modules, "bpy", raising=False)
    with pytest.raises(SystemExit) as exc:
        bpy_exit.exit_process(3)
    assert exc.value.code == 3
    with pytest.raises(SystemExit) as exc:
        bpy_exit.run_and_exit(lambda: 4)
    assert exc.value.code == 4


def test_plain_python_process(tmp_path):
    """No bpy: the interpreter's own exit, with an uncaught exception giving 1 and its traceback."""
    code = "from atlas_addon import bpy_exit\ndef main():\n    raise KeyError('nope')\nbpy_exit.run_and_exit(main)\n"
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "KeyError: 'nope'" in proc.stderr
