#!/usr/bin/env bash
# Idempotent set-up of the pinned development environment in .venv (Python 3.11 required:
# bpy 5.0.1 wheels exist only for CPython 3.11). Re-installs only when requirements.txt changes.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PY="$cand"; break
    fi
  done
fi
[ -n "$PY" ] || { echo "setup: Python 3.11 is required (bpy 5.0.1 is built for CPython 3.11)" >&2; exit 1; }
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
stamp=".venv/.requirements.sha256"
want="$(sha256sum requirements.txt | cut -d' ' -f1)"
if [ -x .venv/bin/python ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
echo "setup: creating .venv with pinned packages (bpy is ~1.2 GB, first run takes a minute)"
"$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -r requirements.txt
# OpenImageIO 3.0.10.1 declares numpy>=2 but works with numpy 1.26 (which bpy 5.0.1 needs).
.venv/bin/python -m pip install -q --no-deps OpenImageIO==3.0.10.1
.venv/bin/python -c "import bpy, numpy, pxr; print('setup: bpy', bpy.app.version_string, 'numpy', numpy.__version__)"
echo "$want" > "$stamp"
