#!/usr/bin/env bash
# The main job: set up the pinned environment, then build an ATLAS human in Blender (bpy module):
# writes out/ATLAS.blend, a Workbench preview out/ATLAS.png, exports (FBX, glTF binary, USD) and a
# JSON summary (parameters, measurements, timings). Extra arguments go to headless/make_human.py,
# e.g. `bash scripts/main.sh --random 7` or `--preset average_male --pose t`.
# The default identity (the athletic_female preset) steps aside when the arguments choose one
# (--preset / --random: make_human.py refuses both at once) or another model (--model: its presets and
# expression names are its own, so the default smile goes too).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
identity=(--preset athletic_female)
look=(--expression mouthSmileLeft=0.35 --expression mouthSmileRight=0.35)
for arg in "$@"; do
  case "$arg" in
    --preset | --preset=* | --random | --random=*) identity=() ;;
    --model | --model=*) identity=(); look=() ;;
  esac
done
exec .venv/bin/python headless/make_human.py "${identity[@]}" --pose demo "${look[@]}" \
  --export fbx,glb,usd --out out "$@"
