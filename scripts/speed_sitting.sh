#!/usr/bin/env bash
# Every speed figure the README and docs/performance.md quote, measured in one sitting on one
# machine, into one Markdown file (default target/speed-sitting/sitting.md): the machine (CPU
# model, clock, cores) and the load average before and after each step; `make bench`'s
# criterion medians (scripts/criterion_table.py, only this sitting's), `make bench-worst-tick`
# (instructions), `make bench-peers` (fit, rollout, step, RMSE beside the Python peers),
# `make bench-logging` (whole `ccp run` processes with their session files, both encodings) and
# `time make reproduce` from an empty target/reproduce after the release build.
# usage: scripts/speed_sitting.sh [OUT.md]    (SITTING_SKIP="reproduce peers" skips steps)
set -uo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/speed-sitting/sitting.md}
mkdir -p "$(dirname "$out")"
log="${out%.md}.log"
dir=$(dirname "$out")
: > "$log"
skip=" ${SITTING_SKIP:-} "
PY=${PYTHON:-.venv/bin/python}
MAKE=${MAKE:-make}
load() { cut -d' ' -f1-3 /proc/loadavg; }
failed=0
{
  echo "# Speed, one sitting"
  echo
  echo "- commit: $(git rev-parse --short HEAD 2>/dev/null || echo unknown)$(git diff --quiet 2>/dev/null || echo ' (+ uncommitted changes)')"
  echo "- machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(grep -m1 'cpu MHz' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //') MHz (/proc/cpuinfo)"
  echo "- started $(date -u '+%Y-%m-%d %H:%M:%S') UTC, load average $(load)"
} > "$out"
step() {
  local name=$1; shift
  if [[ $skip == *" $name "* ]]; then echo "- $name: skipped (SITTING_SKIP)" >> "$out"; return; fi
  local t0 l0 rc
  t0=$(date +%s); l0=$(load)
  echo "== $name: $*" >> "$log"
  "$@" > "$dir/$name.txt" 2>> "$log"; rc=$?
  {
    echo
    echo "## $name"
    echo
    echo "\`$*\`: $(date -u -d @"$t0" '+%H:%M:%S')–$(date -u '+%H:%M:%S') UTC, load average $l0 → $(load), exit code $rc"
    echo
    cat "$dir/$name.txt"
  } >> "$out"
  [[ $rc == 0 ]] || failed=1
}
since=$(date +%s)
$MAKE --no-print-directory venv >> "$log" 2>&1
step criterion $MAKE --no-print-directory bench
if [[ $skip != *" criterion "* ]]; then
  { echo; echo "### criterion medians of this sitting"; echo; $PY scripts/criterion_table.py target/criterion --since "$since"; } >> "$out"
fi
step worst-tick $MAKE --no-print-directory bench-worst-tick
step peers $MAKE --no-print-directory bench-peers
step logging $MAKE --no-print-directory bench-logging
repro() {
  $MAKE --no-print-directory target/release/ccp > /dev/null || return 1
  rm -rf target/reproduce
  local TIMEFORMAT='%R s wall, %U s user, %S s system (make reproduce, after the build)'
  { time $MAKE --no-print-directory reproduce > /dev/null 2>> "$log"; } 2>&1
}
step reproduce repro
echo >> "$out"
echo "Ended $(date -u '+%Y-%m-%d %H:%M:%S') UTC, load average $(load)." >> "$out"
echo "$out"
exit $failed
