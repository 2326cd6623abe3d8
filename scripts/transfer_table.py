#!/usr/bin/env python3
"""Transfer of Θ between pilots on sim:hualex (issue 4, the paper's Fig. 8): pilot A learns
from Θ = 0 for 130 cycles (data/config/hualex-learn.ron); then B and C each learn for 50
cycles twice, from Θ = 0 and from A's Θ, with the convergence test of
data/config/hualex-transfer.ron. Seeds 1-N. Runs target/debug/ccp (or $CCP); no packages
needed. Usage: scripts/transfer_table.py [SEEDS] [OUTDIR]   (`make transfer-table`)."""
import os, re, statistics, subprocess, sys

CCP = os.environ.get("CCP", "target/debug/ccp")
SEEDS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
OUT = sys.argv[2] if len(sys.argv) > 2 else "target/transfer-table"
LEARN_A = "data/config/hualex-learn.ron"
TRANSFER = "data/config/hualex-transfer.ron"
os.makedirs(OUT, exist_ok=True)
LINE = re.compile(r"^(\w+): learned .* after (\d+) updates .*; R ([0-9.]+) → ([0-9.]+)( \(converged\))?$")


def learn(*args):
    """{joint: (updates, converged, first R, last R)} of one `ccp run --learn`."""
    p = subprocess.run([CCP, "run", "--learn", *args], capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"ccp run --learn {' '.join(args)} ended with {p.returncode}:\n{p.stderr}")
    out = {}
    for line in p.stderr.splitlines():
        m = LINE.match(line)
        if m:
            out[m[1]] = (int(m[2]), bool(m[5]), float(m[3]), float(m[4]))
    if len(out) != 4:
        sys.exit(f"expected 4 learned joints, got {out}:\n{p.stderr}")
    return out


rows = {}  # (pilot, start) -> list over seeds of per-run dicts
for s in range(1, SEEDS + 1):
    a = f"{OUT}/A-{s}.theta.ron"
    learn("--config", LEARN_A, "--pilot", "A", "--seed", str(s), "--params-out", a,
          "-o", f"{OUT}/A-{s}.mcap")
    for pilot in ("B", "C"):
        for start, extra in (("Θ = 0", []), ("A's Θ", ["--params", a])):
            tag = f"{pilot}-{'zero' if not extra else 'fromA'}-{s}"
            r = learn("--config", TRANSFER, "--pilot", pilot, "--cycles", "50", "--seed", str(s),
                      *extra, "--params-out", f"{OUT}/{tag}.theta.ron", "-o", f"{OUT}/{tag}.mcap")
            rows.setdefault((pilot, start), []).append(r)

fmt = lambda v: f"{statistics.mean(v):.0f} ± {statistics.stdev(v):.0f}" if len(v) > 1 else f"{v[0]:.0f}"
print(f"sim:hualex, 50 cycles of {TRANSFER}'s walk, seeds 1-{SEEDS}; A learned 130 cycles from "
      f"Θ = 0 with {LEARN_A}. R: the noiseless evaluations' cost (eq 17), per joint, mean ± SD over "
      "seeds; converged: joints × seeds whose test fired within the 50 cycles, and at which cycle "
      "(1 warm-up + 5 per update).\n")
print("| pilot | start | joint | first R | last R | converged | cycle of convergence (median) |")
print("|---|---|---|---|---|---|---|")
for (pilot, start), runs in rows.items():
    for joint in sorted(runs[0]):
        v = [r[joint] for r in runs]
        conv = [1 + 5 * u for u, c, _, _ in v if c]
        med = f"{statistics.median(conv):.0f}" if conv else "—"
        print(f"| {pilot} | {start} | {joint} | {fmt([x[2] for x in v])} | {fmt([x[3] for x in v])} "
              f"| {len(conv)}/{len(v)} | {med} |")
