#!/usr/bin/env bash
# Build the Blender extension zip, validate it and check that it ships only the add-on.
#
#   bash scripts/build_extension.sh            # -> dist/atlas_body-<version>.zip
#   bash scripts/build_extension.sh OUT_DIR    # -> OUT_DIR/atlas_body-<version>.zip
#
# Uses Blender's own extension CLI (blender_ext.py, shipped inside the pinned bpy wheel, plain Python):
# `build` (which refuses a missing output folder, so it is created here), then `validate` on the zip.
# The file list is then checked against what an installed add-on needs (the entry __init__.py, the
# manifest, LICENSE, NOTICE and atlas_addon/ with its data): a stray file in the source tree fails the
# build here instead of being shipped. Prints the zip's path as the last line.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
out="${1:-dist}"
shopt -s nullglob
clis=(.venv/lib/python3.11/site-packages/bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py)
if [ "${#clis[@]}" -ne 1 ]; then
  echo "build_extension: expected one blender_ext.py inside the bpy wheel, found ${#clis[@]}" >&2
  exit 1
fi
cli="${clis[0]}"
version="$(.venv/bin/python -c 'import tomllib; m = tomllib.load(open("blender_manifest.toml", "rb")); print(m["id"] + "-" + m["version"])')"
mkdir -p "$out"
zip="$out/$version.zip"
rm -f "$zip"
.venv/bin/python "$cli" build --source-dir . --output-dir "$out"
.venv/bin/python "$cli" validate "$zip"
.venv/bin/python - "$zip" <<'EOF'
import sys
import zipfile
from pathlib import PurePosixPath

ROOT_FILES = {"blender_manifest.toml", "__init__.py", "LICENSE", "NOTICE"}
PACKAGE_SUFFIXES = {".py", ".npz", ".json", ".txt"}
REQUIRED = {"__init__.py", "blender_manifest.toml", "atlas_addon/__init__.py", "atlas_addon/data/atlas_default.npz"}

path = sys.argv[1]
names = [n for n in zipfile.ZipFile(path).namelist() if not n.endswith("/")]
bad = []
for n in names:
    p = PurePosixPath(n)
    if len(p.parts) == 1:
        ok = n in ROOT_FILES
    else:
        ok = p.parts[0] == "atlas_addon" and p.suffix in PACKAGE_SUFFIXES and "__pycache__" not in p.parts
    if not ok:
        bad.append(n)
missing = sorted(REQUIRED - set(names))
if bad or missing:
    print(f"build_extension: {path} must hold only the add-on; unexpected: {bad[:20]}, missing: {missing}",
          file=sys.stderr)
    sys.exit(1)
print(f"build_extension: {len(names)} files, only the add-on (entry, manifest, LICENSE, NOTICE, atlas_addon/)")
EOF
echo "$zip"
