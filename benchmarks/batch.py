"""Batch throughput: items per minute and peak RAM per worker of ``headless/batch.py``.

    python benchmarks/batch.py [--count 40] [--workers 2] [--formats usd] [--model PATH] [--motion FILE]

Runs one batch of ``--count`` random identities of the built-in body (static, USD by default) with
``--workers`` local processes in a temporary folder and prints the wall-clock throughput (items per
minute, process start-up included), the per-item time inside the workers and each worker's peak
resident memory (``ru_maxrss``), and the CPU time the whole batch used (all processes), so that the
throughput the cores would give without other load is known on a shared machine.
Goal: >= 60 items/min for static USD on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--formats", default="usd")
    ap.add_argument("--model", default="")
    ap.add_argument("--motion", action="append", default=[])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="atlas_batch_bench_") as tmp:
        cmd = [sys.executable, str(ROOT / "headless" / "batch.py"), "--out", tmp, "--count", str(args.count)]
        cmd += ["--formats", args.formats, "--workers", str(args.workers)]
        if args.model:
            cmd += ["--model", args.model]
        for m in args.motion:
            cmd += ["--motion", m]
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        if proc.returncode != 0:
            print(proc.stdout[-3000:], proc.stderr[-3000:])
            return proc.returncode
        doc = json.loads((Path(tmp) / "manifest.json").read_text())
        items = doc["items"]
        per_item = [sum(r["timings_s"].values()) for r in items]
        n = len(items)
        print(f"batch: {n} items ({args.formats}, {'motions' if args.motion else 'static'}), {args.workers} workers")
        print(f"  wall clock {wall:.1f} s -> {60.0 * n / wall:.1f} items/min (goal >= 60 for static USD on 2 cores)")
        print(
            f"  per item in a worker: median {statistics.median(per_item):.3f} s, max {max(per_item):.3f} s "
            f"(create {statistics.median(r['timings_s']['create'] for r in items):.3f} s, "
            f"export {statistics.median(r['timings_s'].get('export', 0.0) for r in items):.3f} s)"
        )
        cores = os.cpu_count() or 1
        print(
            f"  CPU {cpu:.1f} s = {cpu / n:.2f} CPU-s per item (start-up included); the machine's load gave the "
            f"workers {cpu / wall:.2f} of {cores} cores -> {60.0 * min(args.workers, cores) * n / cpu:.0f} items/min "
            f"with {min(args.workers, cores)} free cores"
        )
        for w in doc["run"]["workers"]:
            print(
                f"  worker {w['shard']}: {w['ran']} items in {w['seconds']:.1f} s, peak RSS {w['peak_rss_mb']:.0f} MB"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
