#!/usr/bin/env python3
"""The learning table of the README: Θ learned online on the knee (seeds 1-5), evaluated on
paper-sine beside DMP-HIL, feedback and the hand-set CCP. Runs target/debug/ccp (or $CCP); no
packages needed. The seeds' sessions run in parallel, --jobs at a time (default: every core;
scripts/jobs.py); the table is the same whatever the number.
Usage: scripts/learn_table.py [SEEDS] [OUTDIR] [--jobs N]   (`make learn-table`)."""
import os, re, statistics, subprocess, sys

from jobs import ARGS, run_all

CCP = os.environ.get("CCP", "target/debug/ccp")
SEEDS = int(ARGS[0]) if len(ARGS) > 0 else 5
OUT = ARGS[1] if len(ARGS) > 1 else "target/learn-table"
os.makedirs(OUT, exist_ok=True)
ROW = re.compile(r"^\s*(\d+)(\*?)\s+([0-9.]+)\s+([0-9.]+)\s*$")


def run(*args, label=None, stops=None):
    """stderr of `ccp run`; exit code 1 (the run ended in the safe state) is a result, counted
    in `stops` as (label, its message)."""
    p = subprocess.run([CCP, "run", *args], capture_output=True, text=True)
    if p.returncode == 1 and label:
        stop = [l for l in p.stderr.splitlines() if "safe state" in l][0]
        stops.append((label, stop.split(": ", 1)[1]))
    elif p.returncode != 0:
        sys.exit(f"ccp run {' '.join(args)} failed:\n{p.stderr}")
    return p.stderr


def cycles(stderr):
    """{cycle: (max, mean)} of the end-of-run summary (one joint)."""
    out = {}
    for line in stderr.splitlines():
        m = ROW.match(line)
        if m:
            out[int(m[1])] = (float(m[3]), float(m[4]))
    return out


def metrics(c):
    steady = [c[k][1] for k in (2, 3, 4, 6, 7, 8, 10, 11)]
    return {"c5max": c[5][0], "c5mean": c[5][1], "c9max": c[9][0], "c9mean": c[9][1],
            "steady": statistics.mean(steady)}


def learn(config, seed, name, stops):
    theta = f"{OUT}/{name}-{seed}.theta.ron"
    err = run("--config", config, "--learn", "--seed", str(seed), "--params-out", theta,
              "-o", f"{OUT}/{name}-{seed}.mcap", label=f"learning ({name}), seed {seed}", stops=stops)
    line = [l for l in err.splitlines() if "learned" in l][0]
    ev = run("--config", "data/config/knee-lag-matched.ron", "--params", theta,
             "--seed", str(seed), "--protocol", "paper-sine", "-o", f"{OUT}/{name}-{seed}.eval.mcap",
             label=f"CCP learned ({name}), seed {seed}", stops=stops)
    return metrics(cycles(ev)), f"seed {seed} {name}: {line.strip()}"


def evaluated(s, config, controller, tag, label):
    """The metrics of one evaluation run on paper-sine; `controller` None: the config's."""
    def task():
        stops = []
        extra = ["--controller", controller] if controller else []
        err = run("--config", config, *extra, "--protocol", "paper-sine", "--seed", str(s),
                  "-o", f"{OUT}/{tag}-{s}.mcap", label=f"{label}, seed {s}", stops=stops)
        return metrics(cycles(err)), None, stops
    return task


def learned(s, config, name):
    def task():
        stops = []
        m, note = learn(config, s, name, stops)
        return m, note, stops
    return task


def replayed(s):
    """Replay: a walk recorded without coupling (40 cycles of `learning`), then a whole learning
    run over its first 16 cycles in simulation, then the same evaluation."""
    def task():
        stops = []
        rec = f"{OUT}/walk-{s}.mcap"
        run("--config", "data/config/knee-learn.ron", "--protocol", "learning:40", "--seed", str(s),
            "-o", rec, label=f"recording, seed {s}", stops=stops)
        theta = f"{OUT}/replay-{s}.theta.ron"
        p = subprocess.run([CCP, "learn-ccp", rec, "--mode", "replay", "--cycles", "16",
                            "--iterations", "15", "--seed", str(s), "-o", theta],
                           capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"learn-ccp --mode replay failed:\n{p.stderr}")
        line = [l for l in p.stderr.splitlines() if "best Θ" in l][0]
        ev = run("--config", "data/config/knee-lag-matched.ron", "--params", theta, "--seed", str(s),
                 "--protocol", "paper-sine", "-o", f"{OUT}/replay-{s}.eval.mcap",
                 label=f"CCP replay-learned, seed {s}", stops=stops)
        return metrics(cycles(ev)), f"seed {s} replay: {line.strip()}", stops
    return task


# Per seed, in the order the rows and notes are printed (the order of the serial script).
ORDER = (
    ("DMP-HIL", lambda s: evaluated(s, "data/config/paper.ron", "dmp", "dmp", "DMP-HIL")),
    ("feedback", lambda s: evaluated(s, "data/config/paper.ron", "feedback", "fb", "feedback")),
    ("CCP hand-set Θ", lambda s: evaluated(s, "data/config/knee-lag-matched.ron", None, "ccp",
                                           "CCP hand-set")),
    ("CCP learned Θ (paper's Θ)", lambda s: learned(s, "data/config/knee-learn-paper.ron", "paper")),
    ("CCP learned Θ (reduced)", lambda s: learned(s, "data/config/knee-learn.ron", "reduced")),
    ("CCP replay-learned Θ", replayed),
)
work = [(key, make(s)) for s in range(1, SEEDS + 1) for key, make in ORDER]
rows = {key: [] for key, _ in ORDER}
notes, SAFE_STOPS = [], {}
for (key, _), (m, note, stops) in zip(work, run_all([task for _, task in work])):
    rows[key].append(m)
    if note:
        notes.append(note)
    for label, stop in stops:
        SAFE_STOPS.setdefault(label, []).append(stop)

fmt = lambda v: f"{statistics.mean(v):.2f} ± {statistics.stdev(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}"
print(f"Physical strap torque |N·m| on paper-sine, mean ± SD over seeds 1-{SEEDS} "
      "(learning: learning:120 with the same seed; evaluation with lag-matched coupling)\n")
print("| controller | cycle 5 max | cycle 5 mean | cycle 9 max | cycle 9 mean | steady mean |")
print("|---|---|---|---|---|---|")
for name, ms in rows.items():
    cols = [fmt([m[k] for m in ms]) for k in ("c5max", "c5mean", "c9max", "c9mean", "steady")]
    print(f"| {name} | " + " | ".join(cols) + " |")
dmp = rows["DMP-HIL"]
print("\nRatio to DMP-HIL (per seed, then mean ± SD):\n")
print("| controller | cycle 5 max | cycle 5 mean | cycle 9 max | cycle 9 mean |")
print("|---|---|---|---|---|")
for name, ms in rows.items():
    if name == "DMP-HIL":
        continue
    cols = [fmt([m[k] / d[k] for m, d in zip(ms, dmp)]) for k in ("c5max", "c5mean", "c9max", "c9mean")]
    print(f"| {name} | " + " | ".join(cols) + " |")
print()
for label, stops in SAFE_STOPS.items():
    for stop in stops:
        print(f"safe stop: {label}: {stop} (its later cycles are in the safe state)")
for n in notes:
    print(n)
