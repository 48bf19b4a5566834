"""Milliseconds per Model.forward, with and without correctives, single-threaded.

Usage: .venv/bin/python benchmarks/forward.py [--repeat N] [--model PATH]

Runs the synthetic test model at ~1k / ~14k / ~100k vertices and the built-in default body (if
installed). BLAS is pinned to one thread so the numbers are single-threaded. The goal on the
default body is <= 2.4 ms at ~14k vertices (the paper reports 2.39 ms on an A100 at 6,890).
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from atlas_addon.core import Params, default_model_path, load_model  # noqa: E402
from atlas_addon.core.testing import make_test_model  # noqa: E402


def bench(model, repeat: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    params = [
        Params(
            shape=rng.normal(size=model.num_shape),
            skeleton=rng.normal(size=model.num_skeleton),
            pose=rng.normal(0, 0.3, (model.num_joints, 3)),
        )
        for _ in range(8)
    ]
    res = {}
    for label, corr in (("no correctives", False), ("with correctives", True)):
        model.forward(params[0], correctives=corr)
        times = []
        for i in range(repeat):
            t0 = time.perf_counter()
            model.forward(params[i % len(params)], correctives=corr)
            times.append(time.perf_counter() - t0)
        res[label] = 1000 * float(np.median(times))
    if model.correctives is not None and not model.correctives.is_empty:
        state = model.correctives.new_state()
        pose = params[0].resolved(model).pose.copy()
        state.update(pose)
        times = []
        for i in range(repeat):
            pose[1 + i % (model.num_joints - 1)] += 0.01
            t0 = time.perf_counter()
            state.update(pose)
            times.append(time.perf_counter() - t0)
        res["incremental correctives (1 joint)"] = 1000 * float(np.median(times))
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--model", type=Path, help="also benchmark this model file")
    args = ap.parse_args()
    cases = [
        ("test model ~1k", make_test_model(ring=12, rings_per_tube=5)),
        ("test model ~14k", make_test_model(ring=48, rings_per_tube=17)),
        ("test model ~100k", make_test_model(ring=96, rings_per_tube=61)),
    ]
    if default_model_path().is_file():
        cases.append(("default body", load_model()))
    if args.model:
        cases.append((args.model.name, load_model(args.model)))
    print(f"{'model':<22}{'V':>8}{'J':>5}  median ms per forward (single thread)")
    for name, m in cases:
        r = bench(m, args.repeat)
        cols = "  ".join(f"{k}: {v:7.2f}" for k, v in r.items())
        print(f"{name:<22}{m.num_vertices:>8}{m.num_joints:>5}  {cols}")


if __name__ == "__main__":
    main()
