"""The style gate must not depend on where the repository was cloned.

The repository root is itself a package (the extension's ``__init__.py``), so ruff derives module names from the
clone directory's name: ``git clone ... atlas-blender`` (GitHub's default for a hyphenated repository name) made
``ruff check .`` fail with N999 on every ``__init__.py`` before a single test ran.
"""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_ruff_passes_in_a_hyphenated_clone_directory(tmp_path):
    clone = tmp_path / "atlas-for-blender"
    clone.mkdir()
    shutil.copy(ROOT / "pyproject.toml", clone / "pyproject.toml")
    inits = [ROOT / "__init__.py", *sorted((ROOT / "atlas_addon").rglob("__init__.py"))]
    for src in inits:
        dst = clone / src.relative_to(ROOT)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    proc = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--select", "N", "."],
        cwd=clone,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
