"""Evaluate an ATLAS model with numpy only (no Blender) and write the posed mesh as an OBJ.

    .venv/bin/python headless/forward_obj.py --out out/ [--model PATH] [--preset NAME | --random SEED]
                                   [--params params.json] [--no-correctives]

Uses the built-in default body when installed, otherwise (or with --test-model) the synthetic
test model. Prints progress and a one-line summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

if __name__ == "__main__":
    from headless.environment import require

    require("numpy", script="forward_obj.py")

import numpy as np  # noqa: E402

from atlas_addon.bpy_exit import run_and_exit  # noqa: E402
from atlas_addon.core import Params, default_model_path, load_model  # noqa: E402
from atlas_addon.core.testing import make_test_model  # noqa: E402


def write_obj(path: Path, vertices: np.ndarray, model) -> None:
    polys = model.polygons
    uvs = model.polygon_uvs
    lines = [f"# ATLAS {model.name}: {model.num_vertices} vertices\n"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices]
    if polys is not None:
        sizes, corners = polys
        if uvs is not None:
            lines += [f"vt {u:.6f} {v:.6f}\n" for u, v in uvs]
        start = 0
        for n in sizes:
            idx = corners[start : start + n] + 1
            if uvs is not None:
                lines.append("f " + " ".join(f"{v}/{start + k + 1}" for k, v in enumerate(idx)) + "\n")
            else:
                lines.append("f " + " ".join(str(v) for v in idx) + "\n")
            start += n
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in model.faces]
    path.write_text("".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out"))
    ap.add_argument("--model", type=Path)
    ap.add_argument("--test-model", action="store_true", help="use the synthetic test model")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--preset")
    g.add_argument("--random", type=int, metavar="SEED")
    ap.add_argument("--params", type=Path, help="JSON file with Params fields")
    ap.add_argument("--no-correctives", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.test_model or (args.model is None and not default_model_path().is_file()):
        print("[atlas] using the synthetic test model (the default body is not installed)")
        model = make_test_model()
    else:
        model = load_model(args.model)
    print(f"[atlas] loaded {model!r} in {time.perf_counter() - t0:.2f} s")
    params = Params()
    if args.preset:
        params = model.presets[args.preset]
    elif args.random is not None:
        params = model.sample_params(args.random)
    if args.params:
        params = Params.from_dict(json.loads(args.params.read_text()))
    t1 = time.perf_counter()
    out = model.forward(params, correctives=not args.no_correctives)
    ms = 1000 * (time.perf_counter() - t1)
    args.out.mkdir(parents=True, exist_ok=True)
    obj = args.out / f"{model.name}.obj"
    write_obj(obj, out.vertices, model)
    height = float(out.vertices[:, 2].max() - out.vertices[:, 2].min())
    print(f"[atlas] forward {ms:.1f} ms; height {height:.3f} m; wrote {obj}")
    return 0


if __name__ == "__main__":
    run_and_exit(main)  # the one exit path of every headless job (a plain sys.exit here: no bpy loaded)
