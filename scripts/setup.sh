#!/usr/bin/env bash
# Idempotent set-up of the pinned development environment in .venv (Python 3.11 required:
# the bpy wheels exist only for CPython 3.11). Re-installs only when requirements.txt changes.
#
# The Blender-version matrix (scripts/test_matrix.sh) re-uses this with two variables:
#   ATLAS_VENV=.cache/venv-bpy-4.2 ATLAS_BPY=4.2.23 bash scripts/setup.sh
# installs the same pinned requirements with bpy==ATLAS_BPY instead of the requirements.txt pin
# (numpy stays at its pin: 1.26.4 is what bpy 4.5/5.0 require, and bpy 4.2's wheel declares no numpy
# bound at all, so without the pin pip would give it a numpy 2 that Blender 4.2 was never built with).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${ATLAS_VENV:-.venv}"
BPY="${ATLAS_BPY:-}"
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY="$cand"; break
    fi
  done
fi
[ -n "$PY" ] || { echo "setup: Python 3.11 is required (the bpy wheels are built for CPython 3.11)" >&2; exit 1; }
# The Khronos glTF validator (npm) for the export tests, pinned, into .cache/ (idempotent; skipped
# without npm: the tests that need it then skip with the reason).
GLTF_VALIDATOR_VERSION="2.0.0-dev.3.10"
validator_dir=".cache/gltf-validator"
if command -v npm >/dev/null 2>&1 && ! grep -qs "\"version\": \"$GLTF_VALIDATOR_VERSION\"" \
    "$validator_dir/node_modules/gltf-validator/package.json"; then
  echo "setup: installing gltf-validator@$GLTF_VALIDATOR_VERSION into $validator_dir"
  mkdir -p "$validator_dir"
  (cd "$validator_dir" && npm install --silent --no-audit --no-fund --no-save "gltf-validator@$GLTF_VALIDATOR_VERSION" >/dev/null) \
    || echo "setup: warning: could not install gltf-validator (the glTF validation tests will skip)" >&2
fi
reqs="$(cat requirements.txt)"
if [ -n "$BPY" ]; then
  reqs="$(printf '%s\n' "$reqs" | sed -E "s/^bpy==.*/bpy==${BPY}/")"
fi
stamp="$VENV/.requirements.sha256"
want="$(printf '%s\n' "$reqs" | sha256sum | cut -d' ' -f1)"
if [ -x "$VENV/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
echo "setup: creating $VENV with pinned packages (bpy${BPY:+ $BPY} is ~1.2 GB, first run takes a minute)"
"$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
printf '%s\n' "$reqs" > "$VENV/requirements.txt"
"$VENV/bin/python" -m pip install -q -r "$VENV/requirements.txt"
# OpenImageIO 3.0.10.1 declares numpy>=2 but works with numpy 1.26 (which bpy 4.5/5.0 need).
"$VENV/bin/python" -m pip install -q --no-deps OpenImageIO==3.0.10.1
"$VENV/bin/python" -c "import bpy, numpy, pxr; print('setup: bpy', bpy.app.version_string, 'numpy', numpy.__version__)"
echo "$want" > "$stamp"
