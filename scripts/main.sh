#!/usr/bin/env bash
# The main job: set up the pinned environment, then build an ATLAS human in Blender (bpy module):
# writes out/ATLAS.blend, a Workbench preview out/ATLAS.png, exports (FBX, glTF binary, USD) and a
# JSON summary (parameters, measurements, timings). Extra arguments go to headless/make_human.py,
# e.g. `bash scripts/main.sh --random 7` or `--preset average_male --pose t`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python headless/make_human.py --preset athletic_female --pose demo \
  --expression mouthSmileLeft=0.35 --expression mouthSmileRight=0.35 \
  --export fbx,glb,usd --out out "$@"
