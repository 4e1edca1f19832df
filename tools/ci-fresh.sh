#!/usr/bin/env bash
# The README's test command on a fresh machine, as a new user runs it: clone the current
# commit (HEAD) into a new temporary folder and run `make test` there, which bootstraps a
# fresh venv from requirements.txt and builds ros2_ws from scratch. Prints the pytest
# summary line and the wall times; the exit code is the test run's.
#
#   tools/ci-fresh.sh [PYTEST_ARGS...]        (or: make ci-fresh)
#
# Environment:
#   ISAC_PIP_CACHE=DIR   pip's download cache for the fresh venv (default: pip's own cache,
#                        ~/.cache/pip; "off" downloads every wheel again). The venv itself is
#                        always new: only downloaded files are reused.
#   ISAC_CI_RUNS=N       run `make test` N times in the same clone (default 1): a second run
#                        must pass too (no leftover state or order dependence).
#   ISAC_CI_HOG=N        keep N busy loops running during the tests (CPU load, as a loaded
#                        machine has; default 0).
#   ISAC_CI_KEEP=1       keep the clone after a passing run (a failing one is always kept).
# Only committed work is tested: uncommitted changes of this tree are not in the clone.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
die() { echo "ci-fresh: error: $*" >&2; exit 2; }

REV="$(git -C "$ROOT" rev-parse HEAD 2>/dev/null)" || die "$ROOT is not a git repository"
RUNS="${ISAC_CI_RUNS:-1}"
HOG="${ISAC_CI_HOG:-0}"
[[ "$RUNS" =~ ^[1-9][0-9]*$ ]] || die "ISAC_CI_RUNS must be a positive integer, got '$RUNS'"
[[ "$HOG" =~ ^[0-9]+$ ]] || die "ISAC_CI_HOG must be a non-negative integer, got '$HOG'"
if [ -n "$(git -C "$ROOT" status --porcelain --untracked-files=no 2>/dev/null)" ]; then
  echo "ci-fresh: note: uncommitted changes in $ROOT are not tested (clone of $REV)" >&2
fi

TMP="$(mktemp -d "${TMPDIR:-/tmp}/isac-ci-fresh.XXXXXX")" || die "mktemp failed"
CLONE="$TMP/c"
git clone -q --no-hardlinks "$ROOT" "$CLONE" || die "git clone of $ROOT failed"
git -C "$CLONE" checkout -q --detach "$REV" || die "checkout of $REV failed"

# Nothing of this tree's environment may leak into the fresh one: no sourced workspace
# (tools/env.sh exports these), no venv on PATH, no fixed ROS domain.
for var in VIRTUAL_ENV AMENT_PREFIX_PATH CMAKE_PREFIX_PATH COLCON_PREFIX_PATH PYTHONPATH \
           _ROS_WHEELS_BOOTSTRAP_COMPLETE ROS_DOMAIN_ID ISAC_TEST_DOMAIN ISAC_VENV ISAC_WS \
           ROS_AUTOMATIC_DISCOVERY_RANGE MAKEFLAGS MFLAGS MAKELEVEL; do
  unset "$var"
done
clean_path=""
IFS=: read -r -a parts <<<"$PATH"
for p in "${parts[@]}"; do
  case "$p" in "$ROOT"|"$ROOT"/*|*/.venv/bin) continue ;; esac
  clean_path="${clean_path:+$clean_path:}$p"
done
export PATH="$clean_path"
unset LD_LIBRARY_PATH   # env.sh prepends the venv's library folders
case "${ISAC_PIP_CACHE:-}" in
  '') ;;
  off) export PIP_NO_CACHE_DIR=1 ;;
  *) export PIP_CACHE_DIR="$ISAC_PIP_CACHE" ;;
esac

hogs=()
cleanup() {
  local pid
  for pid in "${hogs[@]}"; do kill "$pid" 2>/dev/null; done
}
trap cleanup EXIT
trap 'cleanup; exit 130' INT TERM

echo "ci-fresh: clone of $REV in $CLONE" >&2
t0=$(date +%s)
(cd "$CLONE" && make setup) >"$TMP/setup.log" 2>&1
rc=$?
t1=$(date +%s)
if [ $rc -ne 0 ]; then
  tail -20 "$TMP/setup.log" >&2
  echo "ci-fresh: make setup failed (exit $rc) after $((t1 - t0)) s; log $TMP/setup.log" >&2
  exit $rc
fi
echo "ci-fresh: make setup (fresh venv + colcon build): $((t1 - t0)) s" >&2

for ((i = 0; i < HOG; i++)); do
  ( while :; do :; done ) &
  hogs+=($!)
done

status=0
for ((run = 1; run <= RUNS; run++)); do
  log="$TMP/test-$run.log"
  s=$(date +%s)
  (cd "$CLONE" && make test PYTEST_ARGS="$*") >"$log" 2>&1
  rc=$?
  e=$(date +%s)
  summary="$(grep -E '^=+ .*[0-9]+ (passed|failed|error|errors|skipped|deselected|no tests ran).* in [0-9.]+s' "$log" | tail -1)"
  [ -n "$summary" ] || summary="(no pytest summary line; last lines:)"$'\n'"$(tail -15 "$log")"
  load=""
  [ "$HOG" -gt 0 ] && load=" with $HOG busy loops"
  echo "ci-fresh: run $run/$RUNS: exit $rc, wall time $((e - s)) s$load" >&2
  echo "$summary"
  if [ $rc -ne 0 ]; then
    grep -E '^(FAILED|ERROR) ' "$log" >&2
    status=$rc
  fi
done
cleanup
hogs=()

echo "ci-fresh: total wall time $(( $(date +%s) - t0 )) s (commit $REV)" >&2
if [ $status -ne 0 ] || [ "${ISAC_CI_KEEP:-0}" = 1 ]; then
  echo "ci-fresh: clone and logs kept in $TMP" >&2
else
  rm -rf "$TMP"
fi
exit $status
