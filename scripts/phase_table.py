#!/usr/bin/env python3
"""Heel-strike timing against the adaptive oscillator as the primitives' phase source (issue
19): `ccp run --phase heel-strike|oscillator` with DMP-HIL and the CCP (hand-set Θ, the
configuration's) on the walks that change speed -- the knee's paper-sine and irregular, the
exoskeleton's walk:free*3,fast*3,slow*3 (pilot A) -- for seeds 1-N. Per walk, the median over
seeds of: the strap torque's peak in the pattern-change cycles (the `*` rows of the run's
summary; on the exoskeleton the largest over the four joints), the mean torque of the other
cycles after the first (irregular changes every cycle: all cycles after the first), and the
trajectory nMSE (mean over joints). Runs target/debug/ccp (or
$CCP); no packages needed. The runs are independent and run in parallel, --jobs at a time
(default: every core; scripts/jobs.py); the table is the same whatever the number.
Usage: scripts/phase_table.py [SEEDS] [OUTDIR] [--jobs N]  (`make phase-table`)."""
import os, re, statistics, subprocess, sys

from jobs import ARGS, run_all

CCP = os.environ.get("CCP", "target/debug/ccp")
SEEDS = int(ARGS[0]) if len(ARGS) > 0 else 5
OUT = ARGS[1] if len(ARGS) > 1 else "target/phase-table"
os.makedirs(OUT, exist_ok=True)
ROW = re.compile(r"^\s*(\d+)(\*?)((?:\s+[0-9.]+)+)\s*$")
NMSE = re.compile(r"trajectory nMSE ([0-9.e+-]+)")
WALKS = (
    ("knee", "paper-sine", ["--protocol", "paper-sine"]),
    ("knee", "irregular", ["--protocol", "irregular"]),
    ("exoskeleton", "free*3,fast*3,slow*3",
     ["--bus", "sim:hualex", "--protocol", "walk:free*3,fast*3,slow*3"]),
)


def run(args, tag):
    p = subprocess.run([CCP, "run", *args, "-o", f"{OUT}/{tag}.mcap"], capture_output=True, text=True)
    if p.returncode not in (0, 1):
        sys.exit(f"ccp run {' '.join(args)} failed:\n{p.stderr}")
    rows = []
    for m in map(ROW.match, p.stderr.splitlines()):
        if m:
            v = [float(x) for x in m[3].split()]
            rows.append((int(m[1]), m[2] == "*", max(v[0::2]), statistics.mean(v[1::2])))
    trans = max(r[2] for r in rows if r[1])
    # irregular changes every cycle: its "steady" mean is over every cycle after the first.
    calm = [r[3] for r in rows if not r[1] and r[0] > 1] or [r[3] for r in rows if r[0] > 1]
    steady = statistics.mean(calm)
    nmse = statistics.mean(float(x) for x in NMSE.findall(p.stderr))
    return trans, steady, nmse, p.returncode


def task(platform, walk, args, controller, phase, s):
    tag = f"{platform}-{walk.replace('*', 'x').replace(',', '-')}-{controller}-{phase}-{s}"
    # The paper's set-up (data/config/paper.ron): DMP-HIL and the CCP with the paper's
    # coupling, as measured for docs/learning.md.
    return lambda: run(["--config", "data/config/paper.ron", *args, "--controller", controller,
                        "--phase", phase, "--seed", str(s)], tag)


cells = [(platform, walk, controller, phase, [task(platform, walk, args, controller, phase, s)
                                              for s in range(1, SEEDS + 1)])
         for platform, walk, args in WALKS
         for controller in ("dmp", "ccp")
         for phase in ("heel-strike", "oscillator")]
results = iter(run_all([t for *_, tasks in cells for t in tasks]))
print("| platform | walk | controller | phase | transition peak, N·m | steady mean, N·m | nMSE | safe stops |")
print("|---|---|---|---|---|---|---|---|")
for platform, walk, controller, phase, tasks in cells:
    ms, stops = [], 0
    for _ in tasks:
        *m, rc = next(results)
        ms.append(m)
        stops += rc == 1
    med = [statistics.median(col) for col in zip(*ms)]
    print(f"| {platform} | {walk} | {controller} | {phase} | {med[0]:.2f} | {med[1]:.2f} | {med[2]:.4f} | {stops} |")
