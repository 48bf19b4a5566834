#!/usr/bin/env python
"""Core benchmark: corrective evaluation alone (numpy, no Blender), in ms.

    .venv/bin/python benchmarks/correctives_core.py [--model PATH] [--repeat 200]

For the default body (when installed) and the synthetic test model (~13.9k vertices, 24 hidden
units per joint group, dense supports: an upper bound), prints the median time of

* full evaluation ``CorrectiveNetwork.evaluate(pose)`` for a random pose (every joint bent),
* incremental ``CorrectiveState.update(pose)`` with one joint changed (left elbow, and a finger
  on the default body) and with every joint changed,
* ``update`` with nothing changed (the handler's idle path).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from atlas_addon.core.model import Model, default_model_path
from atlas_addon.core.testing import make_test_model


def median_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000.0 * statistics.median(times)


def random_pose(model: Model, rng: np.random.Generator, scale: float = 0.6) -> np.ndarray:
    lo = np.asarray(model.arrays.get("pose_limit_min", np.full((model.num_joints, 3), -1.0)))
    hi = np.asarray(model.arrays.get("pose_limit_max", np.full((model.num_joints, 3), 1.0)))
    return rng.uniform(lo, hi) * scale


def bench(label: str, model: Model, repeat: int) -> None:
    net = model.correctives
    if net is None or net.is_empty:
        print(f"{label}: no correctives")
        return
    rng = np.random.default_rng(0)
    poses = [random_pose(model, rng) for _ in range(16)]
    sizes = sum(g.w2.size for g in net.groups)
    print(
        f"{label}: V={model.num_vertices} groups={net.num_groups} hidden={net.num_hidden} "
        f"group vertices={sum(g.vertices.size for g in net.groups)} (distinct {net.active_vertices.size}) "
        f"layer-2 weights={sizes}"
    )
    it = iter(range(10**9))
    full = median_ms(lambda: net.evaluate(poses[next(it) % 16]), repeat)
    print(f"  full evaluate (all joints bent)           {full:8.3f} ms")
    state = net.new_state()
    state.update(poses[0])
    for name in ("elbow_l", "index_02_l", "knee_r", "spine_02"):
        if name not in model.joint_names:
            continue
        j = model.joint_index(name)
        base = poses[0].copy()
        toggles = [base.copy(), base.copy()]
        toggles[1][j] += 0.05
        k = iter(range(10**9))
        inc = median_ms(lambda: state.update(toggles[next(k) % 2]), repeat)  # noqa: B023 - timed right here
        print(
            f"  incremental update, one joint ({name:<9}) {inc:8.3f} ms  "
            f"({state.last_groups_recomputed} groups recomputed)"
        )
    k = iter(range(10**9))
    allj = median_ms(lambda: state.update(poses[next(k) % 16]), repeat)
    print(f"  incremental update, every joint changed   {allj:8.3f} ms")
    same = poses[3]
    state.update(same)
    idle = median_ms(lambda: state.update(same), repeat)
    print(f"  update with nothing changed               {idle:8.3f} ms")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=default_model_path())
    ap.add_argument("--repeat", type=int, default=200)
    a = ap.parse_args(argv)
    if a.model.is_file():
        bench(f"model {a.model.name}", Model.from_file(a.model), a.repeat)
    else:
        print(f"model {a.model}: not installed")
    bench(
        "test model (ring=48, 17 rings/tube, 24 hidden/group)",
        make_test_model(ring=48, rings_per_tube=17, hidden_per_group=24),
        a.repeat,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
