#!/usr/bin/env bash
# The main job: set up the pinned environment, then build a human.
# Currently (foundation stage) this is a numpy-only forward pass that writes an OBJ to out/;
# it becomes the Blender build (.blend + preview PNG + exports) once headless/make_human.py lands.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python headless/forward_obj.py --out out "$@"
