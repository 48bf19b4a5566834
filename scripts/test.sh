#!/usr/bin/env bash
# The whole test suite (unit tests without Blender + Blender tests on the bpy module).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -q "$@"
