"""What the headless jobs need from the interpreter, checked before anything else runs.

The jobs run in the project's ``.venv`` (bpy as a module; ``bash scripts/setup.sh`` makes it) or inside a real
Blender (``blender --background --python headless/JOB.py -- ARGS``). Started with any other Python — ``python
headless/batch.py`` on a machine whose ``python`` is not the venv's — they used to stop in a traceback
(``ModuleNotFoundError: No module named 'numpy'``) that does not say what to do; this says it and exits with
status 2 (the jobs' "bad settings" status).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def require(*modules: str, script: str) -> None:
    """Exit with a message naming the right interpreter when one of ``modules`` cannot be imported."""
    missing = [name for name in modules if importlib.util.find_spec(name) is None]
    if not missing:
        return
    venv = ROOT / ".venv" / "bin" / "python"
    rel = f"headless/{script}"
    args = " ".join(sys.argv[1:]) or "..."
    lines = [
        f"[atlas] error: {rel} needs {', '.join(missing)}, which {sys.executable} does not have.",
        f"[atlas] run it with the project's environment: .venv/bin/python {rel} {args}",
    ]
    if not venv.exists():
        lines.append("[atlas] (create .venv first: bash scripts/setup.sh)")
    if "bpy" in modules:
        lines.append(f"[atlas] or inside Blender: blender --background --factory-startup --python {rel} -- {args}")
    print("\n".join(lines), file=sys.stderr, flush=True)
    raise SystemExit(2)


def peak_rss_mb() -> float | None:
    """This process's peak resident memory in MB, or None where the platform does not say (Windows has
    no ``resource`` module; a job run inside Blender there still works, it just does not print it)."""
    try:
        import resource
    except ImportError:
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0) if sys.platform == "darwin" else peak / 1024.0  # bytes on macOS, KiB on Linux
