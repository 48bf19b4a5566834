"""The core must stay bpy-free: imports only the standard library and numpy."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "atlas_addon" / "core"
BLENDER_MODULES = {"bpy", "mathutils", "bmesh", "gpu", "bpy_extras", "addon_utils", "bl_math", "blf", "aud", "idprop"}
BPY_LAYERS = {
    "bridge",
    "rig",
    "drivers",
    "fit",
    "anim",
    "export",
    "operators",
    "ui",
    "props",
    "registration",
    "api",
    "preferences",
    "character",
}


def _imports(tree: ast.AST) -> list[tuple[int, str, int]]:
    """(level, module, lineno) of every import in a module (including nested ones)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(0, a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module or "", node.lineno))
    return out


def test_core_sources_import_only_stdlib_and_numpy():
    allowed = set(sys.stdlib_module_names) | {"numpy", "__future__"}
    problems = []
    for path in sorted(CORE.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for level, module, line in _imports(tree):
            top = module.split(".")[0]
            if level == 0 and top not in allowed:
                problems.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
            if level == 0 and top in BLENDER_MODULES:
                problems.append(f"{path.relative_to(ROOT)}:{line} imports Blender module {module}")
            if level >= 2 and top in BPY_LAYERS:
                problems.append(f"{path.relative_to(ROOT)}:{line} imports the bpy layer {module}")
            if level == 0 and module.startswith("atlas_addon.") and module.split(".")[1] in BPY_LAYERS:
                problems.append(f"{path.relative_to(ROOT)}:{line} imports the bpy layer {module}")
    assert not problems, "\n".join(problems)


def test_package_init_and_logger_have_no_top_level_bpy_import():
    for rel in ("atlas_addon/__init__.py", "atlas_addon/log.py", "__init__.py"):
        tree = ast.parse((ROOT / rel).read_text())
        for node in tree.body:  # module level only; lazy imports inside functions are fine
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for n in names:
                assert n.split(".")[0] not in BLENDER_MODULES, f"{rel} imports {n} at module level"


def test_core_imports_with_bpy_blocked_in_a_fresh_interpreter():
    code = (
        "import sys, pkgutil, importlib\n"
        f"for m in {sorted(BLENDER_MODULES)!r}: sys.modules[m] = None\n"
        "import atlas_addon, atlas_addon.log, atlas_addon.core\n"
        "import atlas_addon.core as core\n"
        "names = [m.name for m in pkgutil.walk_packages(core.__path__, 'atlas_addon.core.')]\n"
        "for n in names: importlib.import_module(n)\n"
        "from atlas_addon.core.testing import make_test_model\n"
        "m = make_test_model(ring=8, rings_per_tube=3)\n"
        "m.forward()\n"
        f"blocked = {sorted(BLENDER_MODULES)!r}\n"
        "loaded = [k for k in sys.modules if k.split('.')[0] in blocked and sys.modules[k] is not None]\n"
        "assert not loaded, loaded\n"
        "print('OK', len(names))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("OK")
