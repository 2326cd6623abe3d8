#!/usr/bin/env python3
"""Sums the recipe times that scripts/timed_shell.sh logged, by kind of recipe.

Usage: make_timing.py LOG

Prints a Markdown table: per kind the number of recipes, their wall seconds summed, their CPU
(user + system) seconds summed and its share; then the span from the first start to the last
end (the wall time of the whole make, a `cargo build` recipe left out) and the CPU over all
recipes (docs/performance.md,
"make reproduce").
"""
import re
import sys

KINDS = [
    (r"^report\b", "ccp report (reads every session)"),
    (r"^learn-ccp\b", "learn-ccp replay (knee)"),
    (r"/hualex-learn-(alone-)?[ABC]-s\d+\.mcap", "exoskeleton learning runs (130 / 50 cycles)"),
    (r"/hualex-(before|after|alone|dmp|feedback)-[BC]-s\d+\.mcap", "exoskeleton evaluation walks (11 cycles)"),
    (r"/knee-learn-s\d+\.mcap", "knee learning runs"),
    (r"/knee-walk-s\d+\.mcap", "knee recorded walk (learning:40)"),
    (r"/knee-[a-z-]+-s\d+\.mcap", "knee paper-sine / irregular runs"),
    (r"^mkdir\b", "mkdir"),
    (r"cargo\b", "cargo build"),
]


def kind(cmd):
    """The recipe's kind; None for make itself (the sub-make of `reproduce`, whose time is
    its recipes') and for the makefile's own `$(shell …)` calls."""
    words = cmd.split()
    if not words or words[0] in ("make", "sed", "seq", "find", "nproc") or words[0].endswith("/make"):
        return None
    # The ccp command: the words after the binary's path (`$(RCCP)`, any name with `ccp`).
    rest = " ".join(words[1:]) if "ccp" in words[0].rsplit("/", 1)[-1] else cmd
    for pattern, name in KINDS:
        if re.search(pattern, rest):
            return name
    return "other: " + cmd[:60]


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    rows = []
    with open(sys.argv[1]) as f:
        for n, line in enumerate(f, 1):
            parts = line.rstrip("\n").split("\t", 5)
            if len(parts) != 6:
                sys.exit(f"{sys.argv[1]}:{n}: expected 6 tab-separated fields, got {len(parts)}")
            start, end, user, system, rc, cmd = parts
            rows.append((float(start), float(end), float(user or 0), float(system or 0), int(rc), cmd))
    if not rows:
        sys.exit(f"{sys.argv[1]}: no recipe logged")
    rows = [r for r in rows if kind(r[5]) is not None]
    if not rows:
        sys.exit(f"{sys.argv[1]}: no recipe but make's own")
    by = {}
    for start, end, user, system, rc, cmd in rows:
        k = by.setdefault(kind(cmd), [0, 0.0, 0.0])
        k[0] += 1
        k[1] += end - start
        k[2] += user + system
    total_cpu = sum(v[2] for v in by.values())
    # The span of the experiments: a release build that make ran first (and the mkdir beside
    # it) is left out of it.
    timed = [r for r in rows if kind(r[5]) not in ("cargo build", "mkdir")] or rows
    span = max(r[1] for r in timed) - min(r[0] for r in timed)
    print("| recipes | n | wall, s (summed) | CPU, s | CPU share |")
    print("|---|---|---|---|---|")
    for name, (n, wall, cpu) in sorted(by.items(), key=lambda kv: -kv[1][2]):
        print(f"| {name} | {n} | {wall:.1f} | {cpu:.1f} | {100 * cpu / total_cpu:.0f} % |")
    print(f"| all | {len(rows)} | {sum(v[1] for v in by.values()):.1f} | {total_cpu:.1f} | |")
    print()
    cpu = sum(r[2] + r[3] for r in timed)
    print(f"wall time, first start to last end (any cargo build left out): {span:.1f} s; CPU / wall: {cpu / span:.2f}")


if __name__ == "__main__":
    main()
