#!/usr/bin/env python3
"""Replay learning on the exoskeleton (issue 4: `learn-ccp --mode replay` on sim:hualex).

Per seed 1-N: pilot B walks `walk:free*10,fast*5,free*5` without coupling
(data/config/hualex-learn.ron's Θ = 0) and the session is replayed for 15 iterations
(`learn-ccp --mode replay`), all four joints learning together. The Θ found is evaluated
without learning as `make transfer-table` evaluates Θ (physical strap torque |τ|, cycles 3-20 of
the evaluation walk, sensor-noise seeds 101-103), beside the Θ B learns online alone in 130
cycles from Θ = 0 with the same configuration (`hualex-learn-alone-B-sS.theta.ron`, learned
here again). Runs target/debug/ccp (or $CCP), one process at a time; no packages needed.
Usage: scripts/hualex_replay_table.py [SEEDS] [OUTDIR]   (`make hualex-replay-table`)."""
import os, re, statistics, subprocess, sys

CCP = os.environ.get("CCP", "target/debug/ccp")
SEEDS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
OUT = sys.argv[2] if len(sys.argv) > 2 else "target/hualex-replay-table"
LEARN = "data/config/hualex-learn.ron"
EVAL_CONFIG = "data/config/hualex-transfer.ron"
WALK = "walk:free*10,fast*5,free*5"
EVAL_SEEDS = (101, 102, 103)
WARMUP = 2
ITERATIONS = 15
JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
ROW = re.compile(r"^\s*(\d+)(\*?)" + r"\s+([0-9.]+)" * 8 + r"\s*$")
os.makedirs(OUT, exist_ok=True)


def ccp(*args):
    p = subprocess.run([CCP, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if p.returncode != 0:
        sys.exit(f"ccp {' '.join(args)} ended with {p.returncode}:\n{p.stderr}")
    return p.stderr


def evaluate(theta):
    """Per joint: the mean over EVAL_SEEDS of the mean |τ| over cycles WARMUP+1.."""
    per = {j: [] for j in JOINTS}
    for s in EVAL_SEEDS:
        err = ccp("run", "--config", EVAL_CONFIG, "--pilot", "B", "--params", theta,
                  "--protocol", WALK, "--seed", str(s), "-o", "-")
        rows = [m for m in map(ROW.match, err.splitlines()) if m and int(m[1]) > WARMUP]
        for j, name in enumerate(JOINTS):
            per[name].append(statistics.mean(float(m[4 + 2 * j]) for m in rows))
    return {j: statistics.mean(v) for j, v in per.items()}


def c_k(theta):
    return dict(re.findall(r'"(\w+)": \(\s*c_k: ([0-9.eE+-]+)', open(theta).read()))


rows = []
for s in range(1, SEEDS + 1):
    walk, rep, alone = f"{OUT}/walk-B-{s}.mcap", f"{OUT}/replay-B-{s}.theta.ron", f"{OUT}/alone-B-{s}.theta.ron"
    ccp("run", "--config", LEARN, "--pilot", "B", "--protocol", WALK, "--seed", str(s), "-o", walk)
    ccp("learn-ccp", walk, "--mode", "replay", "--iterations", str(ITERATIONS), "--seed", str(s), "-o", rep)
    ccp("run", "--config", LEARN, "--learn", "--pilot", "B", "--seed", str(s), "--params-out", alone, "-o", "-")
    rows.append((evaluate(rep), evaluate(alone), c_k(rep)))
    print(f"seed {s} done", file=sys.stderr)

pm = lambda v: f"{statistics.mean(v):.2f} ± {statistics.stdev(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}"
print(f"Pilot B, seeds 1-{SEEDS}: Θ from replaying a {WALK} recording without coupling "
      f"({ITERATIONS} iterations) against Θ learned online alone (130 cycles from Θ = 0, {LEARN}); "
      f"each evaluated without learning on `{WALK}` (sensor-noise seeds "
      f"{', '.join(map(str, EVAL_SEEDS))}, cycles {WARMUP + 1}-20). Mean physical strap torque |τ|, "
      "N·m, mean ± SD over seeds; ratio: replay / online, per seed, then mean ± SD; c_k: the replayed Θ's, "
      "per seed.\n")
print("| joint | replay | online alone | ratio | c_k of the replayed Θ |")
print("|---|---|---|---|---|")
for j in JOINTS:
    rep = [r[0][j] for r in rows]
    alo = [r[1][j] for r in rows]
    ratio = [a / b for a, b in zip(rep, alo)]
    cks = ", ".join(f"{float(r[2][j]):.0f}" for r in rows)
    print(f"| {j} | {pm(rep)} | {pm(alo)} | {pm(ratio)} | {cks} |")
