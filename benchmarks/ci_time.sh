#!/usr/bin/env bash
# The time of `.ci/run` (install and the whole default suite) from a fresh clone, for each
# revision given, back to back on this machine, each with empty caches (pip's wheel cache
# aside): a fresh TMPDIR (the suite's compile cache) and XDG_CACHE_HOME (the CLIs').
# Pause other work on the machine first (e.g. kill -STOP a training, -CONT after).
#
#   benchmarks/ci_time.sh REV [REV ...] > benchmarks/results/ci_time/NAME.json
#
# Prints one JSON object: the machine, and per revision its seconds, exit status and
# pytest's summary line. Each revision's log stays in $CI_TIME_WORK (default /tmp/ci_time).
set -u
repo="$(cd "$(dirname "$0")/.." && pwd)"
work="${CI_TIME_WORK:-/tmp/ci_time}"
mkdir -p "$work"
export PIP_CACHE_DIR="${PIP_CACHE_DIR:-$HOME/.cache/pip}"
rows=()
for rev in "$@"; do
  sha="$(git -C "$repo" rev-parse --short "$rev")"
  dir="$work/$sha"
  rm -rf "$dir" "$dir.tmp" "$dir.xdg"
  git clone -q "$repo" "$dir" && git -C "$dir" checkout -q "$sha"
  mkdir -p "$dir.tmp" "$dir.xdg"
  start=$(date +%s)
  (cd "$dir" && TMPDIR="$dir.tmp" XDG_CACHE_HOME="$dir.xdg" .ci/run) > "$dir.log" 2>&1
  rc=$?
  seconds=$(( $(date +%s) - start ))
  summary="$(grep -E '^=+ .*(passed|failed).* in ' "$dir.log" | tail -1 | tr -d '=' | xargs)"
  rows+=("{\"revision\": \"$sha\", \"seconds\": $seconds, \"rc\": $rc, \"pytest\": \"$summary\"}")
done
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
echo "{\"machine\": {\"cpu\": \"$cpu\", \"cores\": $(nproc)}, \"date\": \"$(date -u +%F)\","
echo " \"revisions\": [$(IFS=,; echo "${rows[*]}")]}"
