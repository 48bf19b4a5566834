"""Body by measurements on the default body: measurement cost and solve-to-targets time/accuracy.

Usage: python benchmarks/measure_solve.py [--trials N] [--threads N]

Targets are drawn from prior samples inside ±2.8σ (reachable by construction): all 14
measurements at once, and random subsets, each solved from another sampled body. Prints the time
per solve (wall clock and process CPU), the worst miss of any target, and the time of one
measurement evaluation with and without its Jacobian. The goals (issue 14): every reachable target
within 0.5 cm, <= 1 s per solve on 2 cores. BLAS threads default to 2 (the 2-core machine).
"""

import argparse
import os
import sys

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--trials", type=int, default=12)
ap.add_argument("--threads", type=int, default=2)
args = ap.parse_args()
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, str(args.threads))

import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from atlas_addon.core import load_model  # noqa: E402
from atlas_addon.core.measure import measure, measurer_for, solve_measurements  # noqa: E402


def sample(model, seed):
    for k in range(100):
        p = model.sample_params(seed * 1000 + k)
        if np.abs(p.skeleton).max() < 2.8 and np.abs(p.shape).max() < 2.8:
            return p
    raise RuntimeError("no sample inside the box")


def main() -> int:
    model = load_model()
    t = time.perf_counter()
    m = measurer_for(model)
    print(f"measurer set-up (once per model): {1e3 * (time.perf_counter() - t):.0f} ms, {len(m.names)} measurements")
    ps = [sample(model, s) for s in range(20)]
    for jac in (False, True):
        t = time.perf_counter()
        for p in ps:
            m.evaluate(p, jacobian=jac)
        label = "with Jacobian" if jac else "values only"
        print(f"one evaluation, {label}: {1e3 * (time.perf_counter() - t) / len(ps):.1f} ms")
    rng = np.random.default_rng(1)
    names = list(m.names)
    rows = []
    for trial in range(args.trials):
        goal = measure(model, sample(model, 100 + trial)).to_dict()
        pick = names if trial % 3 == 0 else list(rng.choice(names, size=int(rng.integers(1, 6)), replace=False))
        start = sample(model, 500 + trial)
        w0, c0 = time.perf_counter(), time.process_time()
        rep = solve_measurements(model, start, {n: goal[n] for n in pick})
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        miss = max(abs(t.shortfall) for t in rep.targets.values())
        rows.append((len(pick), wall, cpu, miss, rep.iterations, rep.all_reached))
    for k, wall, cpu, miss, it, ok in rows:
        print(
            f"  {k:2d} targets: {1e3 * wall:6.0f} ms wall, {1e3 * cpu:6.0f} ms CPU, {it:3d} iterations, "
            f"worst miss {1e3 * miss:.2f} mm {'ok' if ok else 'NOT REACHED'}"
        )
    walls = np.array([r[1] for r in rows])
    misses = np.array([r[3] for r in rows])
    print(
        f"solve: median {1e3 * np.median(walls):.0f} ms, max {1e3 * walls.max():.0f} ms (goal <= 1000 ms); "
        f"worst miss {1e3 * misses.max():.2f} mm (goal <= 5 mm); all reached: {all(r[5] for r in rows)}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
