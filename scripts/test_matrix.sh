#!/usr/bin/env bash
# The Blender tests (tests/blender, the headless jobs included) on every supported Blender as the bpy
# module: 4.2 LTS, 4.5 LTS and 5.0, each in its own cached venv (.cache/venv-bpy-<major.minor>/, the
# same pinned requirements as .venv with only the bpy pin swapped; re-used while they are unchanged,
# see scripts/setup.sh; the version requirements.txt pins runs in .venv itself). Prints one result line per version and exits non-zero when any version fails.
#
#   bash scripts/test_matrix.sh                  # all three versions
#   ATLAS_MATRIX="4.2.23" bash scripts/test_matrix.sh -x -k headless   # one version, extra pytest args
#
# Logs: .cache/matrix/bpy-<version>.log. A run that exceeds ATLAS_MATRIX_TIMEOUT seconds (default
# 1800) is stopped and counted as failed (exit 124): a hang at exit is a failure, never a pass.
set -uo pipefail
cd "$(dirname "$0")/.."
VERSIONS="${ATLAS_MATRIX:-4.2.23 4.5.17 5.0.1}"
TIMEOUT="${ATLAS_MATRIX_TIMEOUT:-1800}"
export ATLAS_REQUIRE_DEFAULT="${ATLAS_REQUIRE_DEFAULT:-1}"
PINNED="$(sed -nE 's/^bpy==([0-9.]+).*/\1/p' requirements.txt)"
mkdir -p .cache/matrix
rows=()
status=0
tot_p=0; tot_f=0; tot_s=0
t_all=$(date +%s)
for v in $VERSIONS; do
  mm="${v%.*}"
  venv=".cache/venv-bpy-$mm"
  pin="$v"
  if [ "$v" = "$PINNED" ]; then venv=".venv"; pin=""; fi  # the project's own pin: .venv is that venv
  log=".cache/matrix/bpy-$v.log"
  t0=$(date +%s)
  if ! ATLAS_VENV="$venv" ATLAS_BPY="$pin" bash scripts/setup.sh > "$log.setup" 2>&1; then
    cat "$log.setup" >&2
    rows+=("$(printf '| %-7s | %6s | %6s | %7s | %7s | %7s | %3s | %s |' "$v" - - - - "$(($(date +%s) - t0))" - "set-up failed")")
    status=1
    tot_f=$((tot_f + 1))
    continue
  fi
  t_setup=$(($(date +%s) - t0))
  t1=$(date +%s)
  echo "matrix: bpy $v: pytest tests/blender ($venv)"
  timeout -k 30 "$TIMEOUT" "$venv/bin/python" -m pytest -q -p no:cacheprovider tests/blender "$@" > "$log" 2>&1
  rc=$?
  secs=$(($(date +%s) - t1))
  summary="$(grep -E '^(=+ )?[0-9]+ (passed|failed|skipped|error)' "$log" | tail -n 1 | sed -E 's/^=+ //; s/ =+$//')"
  count() { printf '%s\n' "$summary" | grep -oE "[0-9]+ $1" | grep -oE '^[0-9]+' || echo 0; }
  passed=$(count passed); failed=$(count failed); skipped=$(count skipped); errors=$(count error)
  failed=$((failed + errors))
  note="ok"
  [ "$rc" -eq 124 ] && note="TIMEOUT after ${TIMEOUT} s (hang?)"
  [ "$rc" -ne 0 ] && [ "$rc" -ne 124 ] && note="FAILED (rc $rc), see $log"
  [ "$rc" -ne 0 ] && status=1
  tot_p=$((tot_p + passed)); tot_f=$((tot_f + failed)); tot_s=$((tot_s + skipped))
  # a crash or hang after green tests is a failure too: count the run once in the closing line
  [ "$rc" -ne 0 ] && [ "$failed" -eq 0 ] && tot_f=$((tot_f + 1))
  rows+=("$(printf '| %-7s | %6s | %6s | %7s | %7s | %7s | %3s | %s |' "$v" "$passed" "$failed" "$skipped" "$secs" "$t_setup" "$rc" "$note")")
  if [ "$rc" -eq 0 ]; then tail -n 1 "$log"; else tail -n 80 "$log"; fi
done
echo
echo "| bpy     | passed | failed | skipped | tests s | setup s |  rc | result |"
echo "|---------|--------|--------|---------|---------|---------|-----|--------|"
for r in "${rows[@]}"; do echo "$r"; done
echo "matrix: total $(($(date +%s) - t_all)) s (set-up included)"
echo "matrix: $tot_p passed, $tot_f failed, $tot_s skipped"
exit $status
