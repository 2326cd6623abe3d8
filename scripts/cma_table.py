#!/usr/bin/env python3
"""Covariance adaptation against σ decay (issue 4): Θ learned on the knee online
(`run --learn`, learning:120) and by replay (`learn-ccp --mode replay` over the first 16 cycles
of a 40-cycle walk recorded without coupling, 20 iterations), with the reduced and the paper's
parameterisation, each with `adaptation: decay` (the shipped configurations) and
`adaptation: cma` (the same configuration with that one line added); every learned Θ is
evaluated on paper-sine with lag-matched coupling. Seeds 1-N. Runs target/debug/ccp (or
$CCP); no packages needed. Usage: scripts/cma_table.py [SEEDS] [OUTDIR]   (`make cma-table`)."""
import os, re, statistics, subprocess, sys

CCP = os.environ.get("CCP", "target/debug/ccp")
SEEDS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
OUT = sys.argv[2] if len(sys.argv) > 2 else "target/cma-table"
os.makedirs(OUT, exist_ok=True)
ROW = re.compile(r"^\s*(\d+)(\*?)\s+([0-9.]+)\s+([0-9.]+)\s*$")
KEYS = ("cycle 5 max", "cycle 5 mean", "cycle 9 max", "cycle 9 mean", "steady mean")


def ccp(*args):
    p = subprocess.run([CCP, *args], capture_output=True, text=True)
    if p.returncode not in (0, 1):  # 1: a safe stop, a result of its own (counted)
        sys.exit(f"ccp {' '.join(args)} failed:\n{p.stderr}")
    return p.stderr, p.returncode


def evaluate(theta, seed):
    err, rc = ccp("run", "--config", "data/config/knee-lag-matched.ron", "--params", theta,
                  "--seed", str(seed), "--protocol", "paper-sine", "-o", f"{theta}.eval.mcap")
    c = {int(m[1]): (float(m[3]), float(m[4])) for m in map(ROW.match, err.splitlines()) if m}
    steady = statistics.mean(c[k][1] for k in (2, 3, 4, 6, 7, 8, 10, 11))
    return [c[5][0], c[5][1], c[9][0], c[9][1], steady], rc


def variant(config, adaptation):
    if adaptation == "decay":
        return config
    text = open(config).read()
    out = f"{OUT}/{os.path.basename(config)[:-4]}-cma.ron"
    open(out, "w").write(re.sub(r"(\n\s*)algorithm: (\w+),", r"\1algorithm: \2,\1adaptation: cma,", text, count=1))
    return out


rows = []
for base, par in (("data/config/knee-learn.ron", "reduced"), ("data/config/knee-learn-paper.ron", "paper's Θ")):
    for adaptation in ("decay", "cma"):
        cfg = variant(base, adaptation)
        for mode in ("online", "replay"):
            ms, stops = [], 0
            for s in range(1, SEEDS + 1):
                tag = f"{OUT}/{par[:5]}-{adaptation}-{mode}-{s}"
                if mode == "online":
                    _, rc = ccp("run", "--config", cfg, "--learn", "--seed", str(s),
                                "--params-out", f"{tag}.theta.ron", "-o", f"{tag}.mcap")
                else:
                    _, rc = ccp("run", "--config", cfg, "--protocol", "learning:40", "--seed", str(s),
                                "-o", f"{tag}.walk.mcap")
                    ccp("learn-ccp", f"{tag}.walk.mcap", "--mode", "replay", "--cycles", "16",
                        "--iterations", "20", "--seed", str(s), "-o", f"{tag}.theta.ron")
                m, rc2 = evaluate(f"{tag}.theta.ron", s)
                ms.append(m)
                stops += rc + rc2
            rows.append((par, mode, adaptation, ms, stops))

fmt = lambda v: f"{statistics.mean(v):.2f} ± {statistics.stdev(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}"
print(f"Physical strap torque |N·m| on paper-sine with the learned Θ, mean ± SD over seeds 1-{SEEDS}\n")
print("| parameterisation | learning | adaptation | " + " | ".join(KEYS) + " | safe stops |")
print("|---|---|---|" + "---|" * len(KEYS) + "---|")
for par, mode, adaptation, ms, stops in rows:
    print(f"| {par} | {mode} | {adaptation} | " + " | ".join(fmt([m[k] for m in ms]) for k in range(len(KEYS))) + f" | {stops} |")
