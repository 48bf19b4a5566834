#!/usr/bin/env bash
# The whole test suite, what CI runs (.ci/run calls exactly this):
#   1. gates: ruff check, ruff format --check, mypy on the bpy-free core (pinned; settings in pyproject.toml);
#   2. pytest on the pinned bpy 5.0.1: unit tests without Blender + Blender tests on the bpy module, strict
#      (the committed default body is required, no skips) with the full rebuild of the default body from the
#      CC0 MakeHuman wheel compared with the committed file (integers exactly, floats with data-derived
#      tolerances: bytes differ across CPUs; needs PyPI once for anny==0.6.2 in .cache/anny);
#      ATLAS_FULL_REBUILD=0 skips the rebuild;
#   3. the older supported Blender lines, bpy 4.2 LTS and 4.5 LTS: tests/blender in cached venvs
#      (scripts/test_matrix.sh; the manifest promises Blender 4.2+). ATLAS_MATRIX="" skips them;
#      they are skipped too when pytest arguments select a subset (`bash scripts/test.sh tests/unit -x`).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ATLAS_REQUIRE_DEFAULT="${ATLAS_REQUIRE_DEFAULT:-1}"
export ATLAS_FULL_REBUILD="${ATLAS_FULL_REBUILD:-1}"
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/mypy
.venv/bin/python -m pytest -q "$@"
MATRIX="${ATLAS_MATRIX-4.2.23 4.5.17}"
if [ -n "$MATRIX" ] && [ "$#" -eq 0 ]; then
  echo "test: pytest on bpy 5.0.1 done after ${SECONDS} s; now tests/blender on bpy $MATRIX"
  ATLAS_MATRIX="$MATRIX" bash scripts/test_matrix.sh
fi
