"""`scripts/main.sh` as the README shows it: its default identity must not clash with the user's arguments.

`bash scripts/main.sh --random 7` (the README's own example) failed with "argument --random: not allowed with
argument --preset" because the script always passed `--preset athletic_female`. The script is run here on a copy
with a stub set-up and a stub interpreter that prints the arguments it would pass to make_human.py.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def main_sh(tmp_path):
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "main.sh", tmp_path / "scripts" / "main.sh")
    (tmp_path / "scripts" / "setup.sh").write_text("exit 0\n")
    venv_bin = tmp_path / ".venv" / "bin"
    venv_bin.mkdir(parents=True)
    stub = venv_bin / "python"
    stub.write_text('#!/usr/bin/env bash\nprintf "%s\\n" "$@"\n')
    stub.chmod(0o755)

    def run(*args):
        proc = subprocess.run(["bash", "scripts/main.sh", *args], cwd=tmp_path, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.splitlines()

    return run


def test_default_identity(main_sh):
    argv = main_sh()
    assert argv[0] == "headless/make_human.py"
    assert argv[argv.index("--preset") + 1] == "athletic_female"
    assert "--random" not in argv


@pytest.mark.parametrize("args", [["--random", "7"], ["--random=7"], ["--preset", "average_male", "--pose", "t"]])
def test_user_identity_replaces_the_default(main_sh, args):
    argv = main_sh(*args)
    assert argv.count("--preset") + argv.count("--random") + sum(a.startswith("--random=") for a in argv) == 1
    assert argv[-len(args) :] == args


def test_other_model_drops_the_default_preset_and_expressions(main_sh):
    argv = main_sh("--model", "other.npz")
    assert "--preset" not in argv and "--expression" not in argv
    assert argv[-2:] == ["--model", "other.npz"]


@pytest.mark.parametrize("job", ["make_human.py", "batch.py", "fit_image.py", "forward_obj.py"])
def test_headless_job_without_the_environment_says_how_to_run_it(job, tmp_path):
    """`python headless/batch.py` with a Python that lacks numpy/bpy (``-S``: no site-packages) stops with status 2
    and names the interpreter to use, not a ModuleNotFoundError traceback."""
    proc = subprocess.run(
        [sys.executable, "-S", str(ROOT / "headless" / job), "--out", str(tmp_path / "o")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert f".venv/bin/python headless/{job} --out" in proc.stderr
