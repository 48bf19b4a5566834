#!/usr/bin/env python
"""Print the corrective measurements of a model on its held-out poses (docs/correctives.md).

.venv/bin/python tools/report_correctives.py [--model atlas_addon/data/atlas_default.npz] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from atlas_addon.core.model import Model, default_model_path
from tools.correctives.report import compute_metrics, format_metrics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=default_model_path())
    ap.add_argument("--max-holdout", type=int, default=None, help="use only the first N held-out poses")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    model = Model.from_file(a.model)
    if not model.has_correctives or "correctives" not in model.metadata:
        print(f"{a.model}: no trained corrective block (run tools/train_correctives.py)", file=sys.stderr)
        return 1
    info = model.metadata["correctives"]
    print(
        f"{model!r}\ntrained {info.get('date')} seed {info['training']['seed']} reference {info['reference']} "
        f"data hash {info.get('data_hash')}"
    )
    m = compute_metrics(model, max_holdout=a.max_holdout, log=print)
    print(format_metrics(m))
    if a.json:
        a.json.write_text(json.dumps(m, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
