"""The README's extension build command works on a fresh clone, and the zip installs as a Blender extension.

``test_readme_build_command_on_a_fresh_clone`` copies the tree as a fresh clone holds it (tracked and
untracked-but-not-ignored files: no ``dist/``, no caches), links the set-up ``.venv`` into it (the README's
set-up step), runs exactly the README's command ``bash scripts/build_extension.sh`` there, checks the zip's
file list independently of the script, validates it with Blender's CLI, and installs it into a clean bpy
session in a subprocess (nested package bl_ext.<repo>.<id>: registration, preferences bl_idname, an
operator, a clean disable) with a throw-away BLENDER_USER_RESOURCES, so the developer's Blender
configuration is never touched.
"""

import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README_COMMAND = "bash scripts/build_extension.sh"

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


def _fresh_clone(dest: Path) -> Path:
    """The files a fresh clone of this tree holds (what git would check out, plus new unignored files)."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for rel in (r.decode() for r in listed if r):
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    (dest / ".venv").symlink_to(ROOT / ".venv", target_is_directory=True)  # the README's set-up step
    assert not (dest / "dist").exists()
    return dest


def _blender_ext() -> Path:
    found = sorted((ROOT / ".venv/lib/python3.11/site-packages/bpy").glob("*/scripts/addons_core/bl_pkg/cli/*.py"))
    found = [p for p in found if p.name == "blender_ext.py"]
    if not found:
        pytest.skip("blender_ext.py not shipped with this bpy build")
    return found[0]


def test_readme_shows_the_tested_command():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert README_COMMAND in text
    assert re.search(r"dist/atlas_body-[0-9.]+\.zip", text)


def test_readme_build_command_on_a_fresh_clone(tmp_path, test_model_path):
    clone = _fresh_clone(tmp_path / "clone")
    build = subprocess.run(
        README_COMMAND.split(), cwd=clone, capture_output=True, text=True, timeout=300, env=dict(os.environ)
    )
    assert build.returncode == 0, build.stdout + build.stderr
    manifest = tomllib.loads((clone / "blender_manifest.toml").read_text(encoding="utf-8"))
    zipf = clone / "dist" / f"{manifest['id']}-{manifest['version']}.zip"
    assert build.stdout.strip().splitlines()[-1] == f"dist/{zipf.name}" and zipf.is_file()

    # the file list, checked independently of the script: every add-on file, and nothing else
    names = {n for n in zipfile.ZipFile(zipf).namelist() if not n.endswith("/")}
    want = {"__init__.py", "blender_manifest.toml", "LICENSE", "NOTICE"}
    want |= {
        p.relative_to(clone).as_posix()
        for p in (clone / "atlas_addon").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    }
    assert names == want, (sorted(names - want), sorted(want - names))
    assert "atlas_addon/data/atlas_default.npz" in names
    for forbidden in ("tests/", "docs/", "tools/", "benchmarks/", "headless/", "scripts/", ".ci/", ".venv/"):
        assert not any(n.startswith(forbidden) for n in names), forbidden

    valid = subprocess.run([sys.executable, str(_blender_ext()), "validate", str(zipf)], capture_output=True, text=True)
    assert valid.returncode == 0, valid.stdout + valid.stderr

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

    # a stray file in the source tree is refused, not shipped
    (clone / "notes.txt").write_text("scratch")
    again = subprocess.run(README_COMMAND.split(), cwd=clone, capture_output=True, text=True, timeout=300)
    assert again.returncode != 0 and "notes.txt" in again.stderr, again.stdout + again.stderr
