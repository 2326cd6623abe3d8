#!/usr/bin/env python3
"""Transfer of Θ between pilots on sim:hualex (issue 4, the paper's Fig. 8), measured by what
Θ does rather than by the online stopping test.

Per learning seed 1-N: pilot A learns 130 cycles from Θ = 0 (data/config/hualex-learn.ron).
Pilots B and C then learn for 15, 50 and 130 cycles from A's Θ (data/config/hualex-transfer.ron)
and, as a new pilot would alone, from Θ = 0 (hualex-learn.ron, as A). The 130-cycle runs have
the tolerance rule switched off (min_updates: 1000; OUTDIR/ref-*.ron), so that learning runs to
the end. Every Θ (also Θ = 0 and A's Θ unchanged) is then evaluated without learning on the
same walk (EVAL_WALK) with sensor-noise seeds EVAL_SEEDS: the physical strap torque |τ|
(simulation truth, the per-cycle table `ccp run` prints), per joint, over all cycles but the
first WARMUP.

The pilot's *plateau* per joint is the mean over learning seeds of the evaluated mean |τ|
after 130 cycles from Θ = 0 (what the pilot reaches learning alone for as long as A did).
Θ after N cycles "has converged" when its evaluated mean |τ| is at most (1 + TOL) × the
plateau. The 130-cycle runs from Θ = 0 themselves spread around the plateau over seeds, so
their own count is the ceiling of any count. A last table keeps the online stopping test of
the 50-cycle runs (first / last R, converged, cycle).

Runs target/debug/ccp (or $CCP), one process at a time; no packages needed. Sessions go to
standard output and are discarded (only Θ files are kept in OUTDIR).
Usage: scripts/transfer_table.py [SEEDS] [OUTDIR]   (`make transfer-table`)."""
import os, re, statistics, subprocess, sys, time

CCP = os.environ.get("CCP", "target/debug/ccp")
SEEDS = int(sys.argv[1]) if len(sys.argv) > 1 else 5
OUT = sys.argv[2] if len(sys.argv) > 2 else "target/transfer-table"
LEARN_A = "data/config/hualex-learn.ron"
TRANSFER = os.environ.get("TRANSFER", "data/config/hualex-transfer.ron")  # for experiments
EVAL_WALK = "walk:free*10,fast*5,free*5"  # 20 cycles: 2 speed changes, steady cycles between
EVAL_SEEDS = (101, 102, 103)  # sensor noise of the evaluations (not the learning seeds)
WARMUP = 2  # cycles left out: the right leg, half a cycle behind, is still starting in cycle 2
TOL = 0.10  # the convergence criterion: mean |τ| ≤ (1 + TOL) × the reference's
JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
LINE = re.compile(r"^(\w+): learned .* after (\d+) updates .*; R ([0-9.]+) → ([0-9.]+)( \(converged\))?$")
ROW = re.compile(r"^\s*(\d+)(\*?)" + r"\s+([0-9.]+)" * 8 + r"\s*$")
os.makedirs(OUT, exist_ok=True)
T0 = time.time()


def ccp(*args):
    """stderr and exit status of one `ccp run …` (session discarded); 1 is a safe stop."""
    p = subprocess.run([CCP, "run", *args, "-o", "-"], stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True)
    if p.returncode not in (0, 1):
        sys.exit(f"ccp run {' '.join(args)} ended with {p.returncode}:\n{p.stderr}")
    return p.stderr, p.returncode


def learn(*args):
    """{joint: (updates, converged, first R, last R)} of one `ccp run --learn`."""
    err, rc = ccp("--learn", *args)
    out = {}
    for line in err.splitlines():
        m = LINE.match(line)
        if m:
            out[m[1]] = (int(m[2]), bool(m[5]), float(m[3]), float(m[4]))
    if rc != 0 or len(out) != 4:
        sys.exit(f"ccp run --learn {' '.join(args)}: status {rc}, learned {out}:\n{err}")
    return out


def evaluate(pilot, theta):
    """Per joint, over EVAL_SEEDS: the mean and SD over seeds of mean |τ| (all evaluated
    cycles), and the means of steady mean, transition mean and max |τ|; and safe stops."""
    per = {j: [] for j in JOINTS}
    stops = 0
    for s in EVAL_SEEDS:
        args = ["--config", TRANSFER, "--pilot", pilot, "--protocol", EVAL_WALK, "--seed", str(s)]
        err, rc = ccp(*args, *(["--params", theta] if theta else []))
        stops += rc == 1
        rows = [m for m in map(ROW.match, err.splitlines()) if m]
        if rc != 0 or len(rows) != 20:
            print(f"warning: {pilot} {theta} seed {s}: status {rc}, {len(rows)} cycles",
                  file=sys.stderr)
        changed = {int(m[1]) for m in rows if m[2]}
        trans = changed | {c + 1 for c in changed}  # the right leg meets the change a cycle later
        for j, name in enumerate(JOINTS):
            cyc = [(int(m[1]), float(m[3 + 2 * j]), float(m[4 + 2 * j])) for m in rows]
            cyc = [c for c in cyc if c[0] > WARMUP]
            steady = [mean for c, _, mean in cyc if c not in trans]
            tr = [mean for c, _, mean in cyc if c in trans]
            per[name].append((statistics.mean(x[2] for x in cyc), statistics.mean(steady),
                              statistics.mean(tr), max(x[1] for x in cyc)))
    out = {}
    for name, v in per.items():
        m = [x[0] for x in v]
        out[name] = dict(mean=statistics.mean(m), sd=statistics.stdev(m),
                         steady=statistics.mean(x[1] for x in v),
                         trans=statistics.mean(x[2] for x in v),
                         max=statistics.mean(x[3] for x in v))
    return out, stops


def no_stop(path):
    """`path` with the tolerance rule never firing (min_updates: 1000), written to OUTDIR."""
    text, n = re.subn(r"\bmin_updates: \d+,", "min_updates: 1000,", open(path).read())
    if n != 1:
        sys.exit(f"{path}: expected one `min_updates: N,`")
    out = f"{OUT}/ref-{os.path.basename(path)}"
    open(out, "w").write(text)
    return out


STARTS = ("A's Θ", "Θ = 0")
# The configuration of each start, short and long (130 cycles, no early stop).
CONFIG = {("A's Θ", False): TRANSFER, ("A's Θ", True): no_stop(TRANSFER),
          ("Θ = 0", False): LEARN_A, ("Θ = 0", True): no_stop(LEARN_A)}
RUNS = [(start, n) for start in STARTS for n in (15, 50, 130)]  # (start, cycles)
ev = {}  # (pilot, start, cycles, seed) -> evaluation; cycles 0 = the start itself
online = {}  # (pilot, start) -> [stopping-test results of the 50-cycle runs]
stops = 0
a_runs, a_ck = {}, {}  # seed -> A's stopping-test results; seed -> {joint: c_k}
for pilot in ("B", "C"):
    e, k = evaluate(pilot, None)
    stops += k
    for s in range(1, SEEDS + 1):
        ev[(pilot, "Θ = 0", 0, s)] = e
for s in range(1, SEEDS + 1):
    a = f"{OUT}/A-{s}.theta.ron"
    a_runs[s] = learn("--config", LEARN_A, "--pilot", "A", "--seed", str(s), "--params-out", a)
    a_ck[s] = dict(re.findall(r'"(\w+)": \(\s*c_k: ([0-9.eE+-]+)', open(a).read()))
    print(f"[{time.time() - T0:.0f} s] seed {s}: A learned", file=sys.stderr)
    for pilot in ("B", "C"):
        ev[(pilot, "A's Θ", 0, s)], k = evaluate(pilot, a)
        stops += k
        for start, n in RUNS:
            tag = f"{pilot}-{'fromA' if start == STARTS[0] else 'zero'}-{n}-{s}"
            theta = f"{OUT}/{tag}.theta.ron"
            extra = ["--params", a] if start == STARTS[0] else []
            r = learn("--config", CONFIG[(start, n == 130)], "--pilot", pilot,
                      "--cycles", str(n), "--seed", str(s), *extra, "--params-out", theta)
            if n == 50:
                online.setdefault((pilot, start), []).append(r)
            ev[(pilot, start, n, s)], k = evaluate(pilot, theta)
            stops += k
    print(f"[{time.time() - T0:.0f} s] seed {s}: B and C learned and evaluated", file=sys.stderr)

S = range(1, SEEDS + 1)
pm = lambda v, d=2: f"{statistics.mean(v):.{d}f} ± {statistics.stdev(v):.{d}f}" if len(v) > 1 else f"{v[0]:.{d}f}"
COLS = [("Θ = 0", 0, "Θ = 0"), ("A's Θ", 0, "A's Θ"), ("A's Θ", 15, "A's Θ +15"),
        ("A's Θ", 50, "A's Θ +50"), ("A's Θ", 130, "A's Θ +130"), ("Θ = 0", 15, "Θ = 0 +15"),
        ("Θ = 0", 50, "Θ = 0 +50"), ("Θ = 0", 130, "Θ = 0 +130")]
cvs = [100 * e["sd"] / e["mean"] for x in ev.values() for e in x.values()]
print(f"sim:hualex. Learning seeds 1-{SEEDS}: A learned 130 cycles from Θ = 0 ({LEARN_A}); "
      f"B and C learned N cycles (+N) from A's Θ ({TRANSFER}) or from Θ = 0 ({LEARN_A}); +130: "
      f"the same with min_updates: 1000, no early stop. Each Θ evaluated without learning on "
      f"`{EVAL_WALK}`, sensor-noise seeds {', '.join(map(str, EVAL_SEEDS))}, cycles "
      f"{WARMUP + 1}-20 (cycles 1-{WARMUP}: warm-up). Physical strap torque |τ|, N·m.\n")
print("Evaluation noise: SD over the evaluation seeds of one Θ's mean |τ|, as % of it, over "
      f"all {len(cvs)} Θ × joint evaluations: median {statistics.median(cvs):.1f} %, "
      f"90th percentile {sorted(cvs)[int(0.9 * len(cvs))]:.1f} %, max {max(cvs):.1f} %. "
      f"So the mean of the {len(EVAL_SEEDS)} evaluations has a median SD of "
      f"{statistics.median(cvs) / len(EVAL_SEEDS) ** 0.5:.1f} %. Safe stops in evaluations: {stops}.\n")
print(f"Pilot A's Θ (130 cycles, {LEARN_A}): c_k per joint and seed, and the updates made; "
      "(stopped): the stopping test fired and that joint's learning ended there.\n")
print("| seed | " + " | ".join(JOINTS) + " |")
print("|---|" + "---|" * len(JOINTS))
for s in S:
    print(f"| {s} | " + " | ".join(
        f"{float(a_ck[s][j]):.1f}, {a_runs[s][j][0]}{' (stopped)' if a_runs[s][j][1] else ''}"
        for j in JOINTS) + " |")
print()
for key, title in (("mean", "mean |τ| over the evaluated cycles"),
                   ("steady", "steady cycles' mean |τ|"),
                   ("trans", "transition cycles' mean |τ| (the 2 speed changes and the cycle after each)"),
                   ("max", "max |τ| over the evaluated cycles")):
    print(f"Table: {title}, mean ± SD over learning seeds.\n")
    print("| pilot | joint | " + " | ".join(c[2] for c in COLS) + " |")
    print("|---|---|" + "---|" * len(COLS))
    for pilot in ("B", "C"):
        for j in JOINTS:
            cells = [pm([ev[(pilot, st, n, s)][j][key] for s in S]) if (st, n) != ("Θ = 0", 0)
                     else f"{ev[(pilot, st, n, 1)][j][key]:.2f}" for st, n, _ in COLS]
            print(f"| {pilot} | {j} | " + " | ".join(cells) + " |")
    print()

SHORT = dict(zip(JOINTS, ("lh", "lk", "rh", "rk")))
plateau = {(p, j): statistics.mean(ev[(p, "Θ = 0", 130, s)][j]["mean"] for s in S)
           for p in ("B", "C") for j in JOINTS}
ratio = lambda p, st, n, s, j: ev[(p, st, n, s)][j]["mean"] / plateau[(p, j)]
print("Table: the plateau (mean |τ| after 130 cycles from Θ = 0, mean over learning seeds) and, "
      "per start and N, the evaluated mean |τ| as a ratio to it, mean ± SD over learning seeds "
      f"(converged: ≤ {1 + TOL:.2f}).\n")
NS = (0, 15, 50, 130)
print("| pilot | joint | plateau, N·m | " + " | ".join(
    f"{st} +{n}" if n else st for st in STARTS for n in NS) + " |")
print("|---|---|---|" + "---|" * (2 * len(NS)))
for pilot in ("B", "C"):
    for j in JOINTS:
        cells = []
        for st in STARTS:
            for n in NS:
                cells.append(pm([ratio(pilot, st, n, s, j) for s in S]))
        print(f"| {pilot} | {j} | {plateau[(pilot, j)]:.2f} | " + " | ".join(cells) + " |")
print()
print(f"Table: converged — joints × learning seeds (of {4 * SEEDS}) whose Θ after N cycles has "
      f"an evaluated mean |τ| ≤ {1 + TOL:.2f} × the pilot's plateau; per joint in brackets (of "
      f"{SEEDS}); N = 0 is the start itself. The row Θ = 0, N = 130 is the plateau's own runs: "
      "the ceiling.\n")
print("| pilot | start | " + " | ".join(f"N = {n}" for n in NS) + " |")
print("|---|---|" + "---|" * len(NS))
for pilot in ("B", "C"):
    for start in STARTS:
        cells = []
        for n in NS:
            k = {j: sum(ratio(pilot, start, n, s, j) <= 1 + TOL for s in S) for j in JOINTS}
            cells.append(f"**{sum(k.values())}/{4 * SEEDS}** ("
                         + ", ".join(f"{SHORT[j]} {k[j]}" for j in JOINTS) + ")")
        print(f"| {pilot} | {start} | " + " | ".join(cells) + " |")
print()

print("Table: per learning seed, evaluated mean |τ| of the runs from A's Θ after N = 0 / 15 / 50 "
      f"cycles as a ratio to the pilot's plateau; > {1 + TOL:.2f}: not converged.\n")
print("| pilot | joint | " + " | ".join(f"seed {s}" for s in S) + " |")
print("|---|---|" + "---|" * SEEDS)
for pilot in ("B", "C"):
    for j in JOINTS:
        print(f"| {pilot} | {j} | " + " | ".join(" / ".join(
            f"{ratio(pilot, STARTS[0], n, s, j):.2f}" for n in (0, 15, 50)) for s in S) + " |")
print()

print(f"Table: the online stopping test in the 50-cycle runs ({TRANSFER} from A's Θ, "
      f"{LEARN_A} from Θ = 0). R: the noiseless "
      "evaluations' cost (eq 17), per joint, mean ± SD over seeds; converged: joints × seeds "
      "whose test fired within the 50 cycles, and at which cycle (1 warm-up + 5 per update).\n")
print("| pilot | start | joint | first R | last R | converged | cycle of convergence (median) |")
print("|---|---|---|---|---|---|---|")
for pilot in ("B", "C"):
    for start in reversed(STARTS):
        runs = online[(pilot, start)]
        for joint in JOINTS:
            v = [r[joint] for r in runs]
            conv = [1 + 5 * u for u, c, _, _ in v if c]
            med = f"{statistics.median(conv):.0f}" if conv else "—"
            print(f"| {pilot} | {start} | {joint} | {pm([x[2] for x in v], 0)} | "
                  f"{pm([x[3] for x in v], 0)} | {len(conv)}/{len(v)} | {med} |")
print(f"\n[{time.time() - T0:.0f} s]", file=sys.stderr)
