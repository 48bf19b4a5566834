#!/usr/bin/env python
"""Train the sparse non-linear pose correctives of a model against the reference deformation.

One deterministic command (numpy only)::

    .venv/bin/python tools/train_correctives.py --model atlas_addon/data/atlas_default.npz \
        --out atlas_addon/data/atlas_default.npz

reads the model, replaces its ``correctives`` block with the trained network, records settings,
seed, hashes, date and metrics in ``metadata["correctives"]`` and writes the file with
``model_format.write_npz``. ``--test-model`` trains on the synthetic test humanoid instead.
See docs/correctives.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from atlas_addon.core import model_format as fmt
from atlas_addon.core.model import Model
from atlas_addon.core.testing import make_test_model
from tools.correctives.pipeline import train_correctives, with_correctives
from tools.correctives.reference import ReferenceSettings
from tools.correctives.report import compute_metrics, format_metrics
from tools.correctives.training import TrainSettings
from tools.mh.equivalence import exact_content_sha256


def summary_metrics(m: dict) -> dict:
    """The compact part of the report stored in the metadata."""
    return {
        "holdout_poses": m["holdout_poses"],
        "regions": {
            k: {
                "lbs_mean_mm": round(v["lbs"]["mean_mm"], 4),
                "corrected_mean_mm": round(v["corrected"]["mean_mm"], 4),
                "lbs_max_mm": round(v["lbs"]["max_mm"], 3),
                "corrected_max_mm": round(v["corrected"]["max_mm"], 3),
                "reduction_pct": round(v["reduction_pct"], 1),
            }
            for k, v in m["regions"].items()
        },
        "scenarios": m["scenarios"],
        "locality": m["locality"],
        "totals": m["totals"],
    }


def update_provenance_sidecar(out: Path, meta: dict) -> None:
    """Keep ``<out>.provenance.json`` (written by the body build) true after adding correctives:
    the file hash/size and a summary of how the corrective block was made."""
    import hashlib

    side = out.with_suffix(".provenance.json")
    if not side.is_file():
        return
    prov = json.loads(side.read_text(encoding="utf-8"))
    prov["sha256"] = hashlib.sha256(out.read_bytes()).hexdigest()
    written = fmt.read_npz(out)  # the corrective block is not part of the exact content, but keep it true anyway
    prov["exact_content_sha256"] = exact_content_sha256(written, fmt.parse_metadata(written))
    prov["size_bytes"] = out.stat().st_size
    c = meta.get("correctives", {})
    prov["correctives"] = {
        k: c[k]
        for k in (
            "generator",
            "date",
            "model_hash",
            "data_hash",
            "num_groups",
            "num_hidden",
            "num_group_vertices",
            "reference",
            "total_seconds",
        )
        if k in c
    }
    prov["correctives"]["note"] = (
        "Pose correctives trained by tools/train_correctives.py from the model's own "
        "geometry (no third-party data); see docs/correctives.md."
    )
    side.write_text(json.dumps(prov, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"[correctives] updated {side.name}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--model", type=Path, help="input model file (.npz)")
    src.add_argument("--test-model", action="store_true", help="train on the synthetic test humanoid")
    ap.add_argument("--out", type=Path, required=True, help="output model file (may equal --model)")
    d = TrainSettings()
    r = ReferenceSettings()
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--steps", type=int, default=d.steps)
    ap.add_argument("--num-train", type=int, default=d.num_train)
    ap.add_argument("--num-holdout", type=int, default=d.num_holdout)
    ap.add_argument("--batch", type=int, default=d.batch)
    ap.add_argument("--hidden", type=int, default=d.hidden)
    ap.add_argument("--lr", type=float, default=d.lr)
    ap.add_argument("--l1", type=float, default=d.l1)
    ap.add_argument("--l2", type=float, default=d.l2)
    ap.add_argument("--weights-dtype", choices=["float16", "float32"], default=d.weights_dtype)
    ap.add_argument("--reference", default=r.method, choices=["dqs", "lbs+deltamush", "dqs+deltamush"])
    ap.add_argument("--smooth-iterations", type=int, default=r.smooth_iterations)
    ap.add_argument("--no-restore-volume", action="store_true", help="skip the reference's volume restoration")
    ap.add_argument("--report-holdout", type=int, default=None, help="held-out poses used for the stored metrics")
    ap.add_argument("--metrics-json", type=Path, default=None, help="also write the full metrics as JSON")
    a = ap.parse_args(argv)

    if a.test_model:
        model = make_test_model(correctives=False, ring=32, rings_per_tube=12)
    else:
        model = Model.from_file(a.model)
    settings = TrainSettings(
        seed=a.seed,
        hidden=a.hidden,
        num_train=a.num_train,
        num_holdout=a.num_holdout,
        steps=a.steps,
        batch=a.batch,
        lr=a.lr,
        l1=a.l1,
        l2=a.l2,
        weights_dtype=a.weights_dtype,
    )
    ref = ReferenceSettings(
        method=a.reference, smooth_iterations=a.smooth_iterations, restore_volume=not a.no_restore_volume
    )
    print(f"[correctives] model {model!r}")
    result = train_correctives(model, settings, ref)
    arrays, meta = with_correctives(model, result)
    trained = Model.from_arrays(arrays, meta)
    metrics = compute_metrics(trained, holdout=result.holdout_poses, max_holdout=a.report_holdout, log=print)
    print(format_metrics(metrics))
    arrays, meta = with_correctives(model, result, summary_metrics(metrics))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fmt.write_npz(a.out, arrays, meta)
    # verify: independent re-read, parity with the training-side (stored-precision) forward
    loaded = Model.from_file(a.out)
    worst = 0.0
    for pose in result.holdout_poses[:20]:
        worst = max(worst, float(np.abs(loaded.correctives.evaluate(pose) - result.stored.evaluate(pose)).max()))
    rest = loaded.correctives.evaluate(np.zeros((loaded.num_joints, 3)))
    size = a.out.stat().st_size
    print(
        f"[correctives] wrote {a.out} ({size / 1e6:.2f} MB); loaded network vs training-side stored forward: "
        f"max {worst:.2e} m; rest pose max |Δ| = {np.abs(rest).max():.1e}"
    )
    if a.metrics_json:
        a.metrics_json.write_text(json.dumps(metrics, indent=1, default=float))
    update_provenance_sidecar(a.out, meta)
    if worst > 1e-6 or np.abs(rest).max() != 0.0:
        print("[correctives] ERROR: parity check failed", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
