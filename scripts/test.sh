#!/usr/bin/env bash
# The whole test suite: the ruff gate, the mypy gate, then unit tests without Blender + Blender tests on the bpy module.
# Strict by default: the committed default body is required (no skips) and the full deterministic
# rebuild from the CC0 MakeHuman wheel must reproduce it byte for byte (~1 min; needs PyPI access
# once to download anny==0.6.2 into .cache/anny). Override with ATLAS_FULL_REBUILD=0.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export ATLAS_REQUIRE_DEFAULT="${ATLAS_REQUIRE_DEFAULT:-1}"
export ATLAS_FULL_REBUILD="${ATLAS_FULL_REBUILD:-1}"
# Style gate first (pinned ruff, rules in pyproject.toml): CI fails on lint or formatting drift.
.venv/bin/ruff check .
.venv/bin/ruff format --check .
# Type gate: mypy on the bpy-free core (scope and settings in pyproject.toml [tool.mypy]).
.venv/bin/mypy
exec .venv/bin/python -m pytest -q "$@"
