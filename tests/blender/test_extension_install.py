"""The add-on works when installed as a Blender extension (nested package bl_ext.<repo>.<id>):
registration, preferences bl_idname, an operator, and a clean disable. Runs in a subprocess with a
throw-away BLENDER_USER_RESOURCES so the developer's Blender configuration is never touched."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import sys, bpy
zipf, model = sys.argv[-2], sys.argv[-1]
ok = bpy.ops.extensions.package_install_files(filepath=zipf, repo="user_default", enable_on_install=True)
assert ok == {"FINISHED"}
mods = [a for a in bpy.context.preferences.addons.keys() if a.startswith("bl_ext.") and "atlas" in a]
assert len(mods) == 1, mods
prefs = bpy.context.preferences.addons[mods[0]].preferences
assert prefs is not None and prefs.bl_rna.identifier == "ATLAS_AP_preferences"
bpy.ops.wm.read_homefile(use_empty=True)
assert bpy.ops.atlas.add_human(model_path=model) == {"FINISHED"}
rig = bpy.context.active_object
assert rig.atlas.role == "RIG" and rig.atlas.body is not None
bpy.ops.preferences.addon_disable(module=mods[0])
assert not hasattr(bpy.types.Object, "atlas") and not hasattr(bpy.types, "ATLAS_PT_main")
print("EXTENSION-OK", mods[0])
# the exit helper ships in the zip; it is what a bpy-module script must end with (bpy 4.2/4.5)
import importlib
importlib.import_module(mods[0] + ".atlas_addon.bpy_exit").exit_process(0)
"""


def _blender_ext():
    import bpy

    scripts = Path(bpy.utils.resource_path("LOCAL")) / "scripts"  # …/bpy/5.0 under the bpy module
    found = list((scripts / "addons_core" / "bl_pkg" / "cli").glob("blender_ext.py"))
    if not found:
        pytest.skip("blender_ext.py not shipped with this bpy build")
    return found[0]


def test_installed_extension(tmp_path, test_model_path):
    dist = tmp_path / "dist"
    dist.mkdir()
    build = subprocess.run(
        [sys.executable, str(_blender_ext()), "build", "--source-dir", str(ROOT), "--output-dir", str(dist)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    (zipf,) = dist.glob("*.zip")
    script = tmp_path / "install.py"
    script.write_text(SCRIPT)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    proc = subprocess.run(
        [sys.executable, str(script), str(zipf), test_model_path],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0 and "EXTENSION-OK" in proc.stdout, proc.stdout[-3000:] + proc.stderr[-3000:]
