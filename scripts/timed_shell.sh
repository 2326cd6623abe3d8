#!/usr/bin/env bash
# A SHELL for make that times every recipe line: `make reproduce SHELL=scripts/timed_shell.sh
# TIMING_LOG=FILE` appends one tab-separated line per recipe to FILE: start and end (seconds
# since the epoch), the user and system CPU seconds of the recipe's processes, the exit code
# and the recipe. scripts/make_timing.py sums them by kind (docs/performance.md,
# "make reproduce").
start=$(date +%s.%N)
/bin/bash "$@"
rc=$?
end=$(date +%s.%N)
# `times` prints the shell's own times, then its children's: "0m1.234s 0m0.056s".
# (into a file: `times` in a subshell would report the subshell's.)
tfile=$(mktemp)
times > "$tfile"
{ read -r _ _; read -r cu cs; } < "$tfile"
rm -f "$tfile"
secs() { local m=${1%%m*} s=${1#*m}; s=${s%s}; echo "$m*60+$s" | bc -l; }
if [ -n "${TIMING_LOG:-}" ]; then
  cmd=${*: -1}
  printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$start" "$end" "$(secs "$cu")" "$(secs "$cs")" "$rc" \
    "${cmd//$'\n'/ }" >> "$TIMING_LOG"
fi
exit $rc
