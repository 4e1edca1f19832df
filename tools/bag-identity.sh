#!/usr/bin/env bash
# Bit-identity of mission bags across two commits (issue 12: a refactor must not change what a
# mission computes). Each commit is checked out in a git worktree of its own (the tree you work
# in is not touched), built there by colcon against this tree's venv (bootstrap.sh's build step;
# the venv is only read), and flies the same mission; then tools/bag_identity.py compares the bags' payloads topic by topic.
#
#   tools/bag-identity.sh A B [-- MISSION_ARGS...]
#
# Default mission: --scheme P2 --scenario quick --seed 0 (plus --domain auto where the commit's
# `isac mission` has it; an older commit gets a ROS_DOMAIN_ID of its own instead).
# Environment:
#   BAG_IDENTITY_DIR=DIR  where the worktrees and runs go (default: a new mktemp folder); a
#                         commit whose run DIR/run-SHA/bag exists already is not flown again
#   BAG_IDENTITY_KEEP=1   keep the worktrees (default: removed at the end; the runs are kept)
# Exit: 0 identical payloads on every topic, 1 a difference, 2 a build or mission failed.
set -uo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
die() { echo "bag-identity: error: $*" >&2; exit 2; }

[ $# -ge 2 ] || die "usage: tools/bag-identity.sh A B [-- MISSION_ARGS...]"
A="$(git -C "$ROOT" rev-parse --verify "$1^{commit}" 2>/dev/null)" || die "no commit '$1'"
B="$(git -C "$ROOT" rev-parse --verify "$2^{commit}" 2>/dev/null)" || die "no commit '$2'"
shift 2
[ "${1:-}" = "--" ] && shift
if [ $# -gt 0 ]; then MISSION=("$@"); else MISSION=(--scheme P2 --scenario quick --seed 0); fi

WORK="${BAG_IDENTITY_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/bag-identity.XXXXXX")}"
mkdir -p "$WORK" || die "cannot create $WORK"
export ISAC_VENV="$ROOT/.venv"            # one venv for both builds (same requirements.txt)
[ -x "$ISAC_VENV/bin/python" ] || die "no venv at $ISAC_VENV: run make setup in $ROOT first"

trees=()
cleanup() {
  [ "${BAG_IDENTITY_KEEP:-0}" = 1 ] && return
  local t
  for t in "${trees[@]}"; do git -C "$ROOT" worktree remove --force "$t" 2>/dev/null; done
}
trap cleanup EXIT

fly() {   # fly COMMIT: build it in a worktree, run the mission into $WORK/run-COMMIT
  local rev="$1" short="${1:0:9}" wt="$WORK/wt-${1:0:9}" run="$WORK/run-${1:0:9}"
  if [ -d "$run/bag" ]; then echo "bag-identity: $short: reusing $run" >&2; return 0; fi
  if [ ! -d "$wt" ]; then
    git -C "$ROOT" worktree add -q --detach "$wt" "$rev" || die "git worktree add of $short failed"
  fi
  trees+=("$wt")
  # the shared venv must not be asked for another commit's pins
  cmp -s "$wt/requirements.txt" "$ROOT/requirements.txt" \
    || die "$short: requirements.txt differs from this tree's: build it with a venv of its own"
  local t0; t0=$(date +%s)
  # Step 4 of tools/bootstrap.sh (its colcon build), not bootstrap.sh itself: bootstrap's stamps
  # hash the path of requirements.txt, so run from a worktree it would re-install into the shared
  # venv and re-stamp it, and this tree would then rebuild at its next ./isac call.
  (export ISAC_VENV; . "$wt/tools/env.sh" && cd "$wt/ros2_ws" && nice -n 10 colcon build --symlink-install \
     --event-handlers console_direct- --cmake-args -DBUILD_TESTING=OFF "-DPython3_EXECUTABLE=$ISAC_VENV/bin/python" \
     -Wno-dev) >"$WORK/build-$short.log" 2>&1 \
    || { tail -5 "$WORK/build-$short.log" >&2; die "$short: colcon build failed (log $WORK/build-$short.log)"; }
  local dom=()
  # ./isac without its bootstrap: the worktree's environment, the mission CLI
  isac_wt() { (export ISAC_VENV; . "$wt/tools/env.sh" && cd "$wt" && nice -n 10 python -m isac_bringup.cli "$@"); }
  if isac_wt mission --help 2>/dev/null | grep -q -- '--domain'; then
    dom=(--domain auto)
  else
    export ROS_DOMAIN_ID=$((150 + RANDOM % 80))    # before `--domain`: a domain of its own
  fi
  echo "bag-identity: $short: built in $(( $(date +%s) - t0 )) s; isac mission ${MISSION[*]} ${dom[*]}" >&2
  isac_wt mission "${MISSION[@]}" "${dom[@]}" --out "$run" >"$WORK/mission-$short.log" 2>&1 \
    || { tail -5 "$WORK/mission-$short.log" >&2; die "$short: mission failed (log $WORK/mission-$short.log)"; }
  echo "bag-identity: $short: mission done in $(( $(date +%s) - t0 )) s (with the build)" >&2
}

fly "$A"
fly "$B"
echo "A = $(git -C "$ROOT" log -1 --format='%h %s' "$A" | cut -c1-90)"
echo "B = $(git -C "$ROOT" log -1 --format='%h %s' "$B" | cut -c1-90)"
echo "mission: ${MISSION[*]}; runs in $WORK"
(. "$ROOT/tools/env.sh" && python "$ROOT/tools/bag_identity.py" "$WORK/run-${A:0:9}/bag" "$WORK/run-${B:0:9}/bag")
