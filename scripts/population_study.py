#!/usr/bin/env python3
"""The population study (issue 19, docs/population.md): N seeded pilots who differ in body and
in how they walk (`ccp make-pilot --population N --seed SEED`, sim::population), each on the
exoskeleton with DMP-HIL, feedback, the CCP with the hand-set Θ, the CCP learned alone, and
the CCP started from the reference pilot A's Θ; and, for the phase source, DMP-HIL, the
hand-set CCP and the CCP learned alone again with `--phase oscillator` (the others use the
default heel-strike timing).

Learning: pilot A learns LEARN_CYCLES cycles from Θ = 0 (data/config/hualex-learn.ron); each
pilot then learns LEARN_CYCLES cycles alone (hualex-learn.ron, from Θ = 0) and from A's Θ
(hualex-transfer.ron), both with the tolerance rule off (min_updates 1000), so that every run
lasts LEARN_CYCLES cycles and the per-cycle strap torque shows where it levels off. "Cycles to
plateau": over the walk's steady free-speed cycles (the fast segments cost more whatever Θ
is; the first two cycles of each segment left out), the first cycle from which the 5-cycle
moving mean of the per-cycle mean |τ| (over the four joints) stays within 10 % of the run's
plateau, the mean of its last 10 such cycles ("first within": the first cycle whose window is
within 10 %, whether or not it stays). A run that ends in the safe state is counted
and its metrics are those of the cycles it walked.

Evaluation (no learning, sensor-noise seed 1): EVAL_WALK with the pilot's own step-to-step
variability. Transition torque: the largest per-cycle max |τ| over the four joints in the
cycles where the speed changes (7 and 11) and the cycle after each (the right leg meets the
change half a cycle later); its ratio to the same pilot's DMP-HIL.
Steady torque: the mean |τ| over joints and the other cycles after the second. nMSE: the mean
over joints of the run's trajectory nMSE (exo vs pilot, truth).

Prints Markdown (median and quartiles over the pilots) and writes OUTDIR/population.svg and
OUTDIR/population.json. Runs target/release/ccp (or $CCP); no packages needed. The sessions
are independent but for those that start from A's Θ, and run in parallel, --jobs at a time
(default: every core; scripts/jobs.py); the results are the same whatever the number.
Usage: scripts/population_study.py [N] [OUTDIR] [LEARN_CYCLES] [--jobs N]   (`make population`)."""
import json, os, re, statistics, subprocess, sys, time

from jobs import ARGS, pool

CCP = os.environ.get("CCP", "target/release/ccp")
N = int(ARGS[0]) if len(ARGS) > 0 else 8
OUT = ARGS[1] if len(ARGS) > 1 else "target/population"
LEARN_CYCLES = int(ARGS[2]) if len(ARGS) > 2 else 100
SEED = 1
LEARN = "data/config/hualex-learn.ron"
TRANSFER = "data/config/hualex-transfer.ron"
EVAL_WALK = "walk:free*6,fast*4,free*4"
# The cycles where the speed changes (1-based) and the cycle after each (the right leg meets
# the change half a cycle later). Not the `*` rows: with step-to-step variability every cycle
# differs from the last, so every row is starred.
TRANSITIONS = {7, 8, 11, 12}
ROW = re.compile(r"^\s*(\d+)(\*?)" + r"\s+([0-9.]+)" * 8 + r"\s*$")
NMSE = re.compile(r"trajectory nMSE ([0-9.e+-]+)")
T0 = time.time()


def ccp(*args):
    p = subprocess.run([CCP, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if p.returncode not in (0, 1):  # 1: a safe stop, counted
        sys.exit(f"ccp {' '.join(args)} ended with {p.returncode}:\n{p.stderr}")
    return p.stderr, p.returncode


def table(err):
    """[(cycle, changed, max |τ| over joints, mean |τ| over joints)] of a run's summary."""
    out = []
    for m in map(ROW.match, err.splitlines()):
        if m:
            v = [float(m[i]) for i in range(3, 11)]
            out.append((int(m[1]), m[2] == "*", max(v[0::2]), statistics.mean(v[1::2])))
    return out


def no_early_stop(config):
    path = f"{OUT}/{os.path.basename(config)[:-4]}-full.ron"
    text = open(config).read()
    text = re.sub(r"min_updates: \d+", "min_updates: 1000", text)
    open(path, "w").write(text)
    return path


# The baselines and the hand-set CCP in the paper's set-up (the paper's coupling), as measured
# for docs/population.md; the learned rows use their own configuration.
PAPER = ("--config", "data/config/paper.ron")


def evaluate(pilot, *args):
    err, rc = ccp("run", "--bus", "sim:hualex", "--pilot", pilot, "--protocol", EVAL_WALK,
                  "--seed", "1", *args, "-o", "-")
    rows = table(err)
    trans = TRANSITIONS
    peak = max(mx for c, _, mx, _ in rows if c in trans)
    steady = statistics.mean(mean for c, _, _, mean in rows if c not in trans and c > 2)
    nmse = statistics.mean(float(x) for x in NMSE.findall(err))
    return {"transition_peak_nm": peak, "steady_mean_nm": steady, "nmse": nmse, "safe_stop": rc == 1}


def steady_free(n):
    """The cycles (1-based) of the learning walk's free-speed segments, the first two of each
    segment left out (the change), up to cycle n: hualex-learn.ron's walk is
    free*20, fast*10, free*20, fast*10, … — its fast cycles cost more whatever Θ is."""
    out, c = [], 0
    for speed, count in (("free", 20), ("fast", 10)) * 10:
        for k in range(count):
            c += 1
            if speed == "free" and k >= 2 and c <= n:
                out.append(c)
    return out


def learn(pilot, config, theta_out, *args):
    err, rc = ccp("run", "--config", config, "--learn", "--pilot", pilot, "--cycles",
                  str(LEARN_CYCLES), *args, "--params-out", theta_out, "-o", "-")
    rows = {c: mean for c, _, _, mean in table(err)}
    cycles = [c for c in steady_free(LEARN_CYCLES) if c in rows]
    means = [rows[c] for c in cycles]
    plateau = statistics.mean(means[-10:])
    moving = [statistics.mean(means[i:i + 5]) for i in range(len(means) - 4)]
    reach = next((cycles[i] for i in range(len(moving)) if all(m <= 1.1 * plateau for m in moving[i:])),
                 cycles[-1])
    first = next((cycles[i] for i in range(len(moving)) if moving[i] <= 1.1 * plateau), cycles[-1])
    return {"plateau_nm": plateau, "cycles_to_plateau": reach, "first5_mean_nm": statistics.mean(means[:5]),
            "cycles_walked": len(rows), "cycles_to_first_within": first,
            "steady_free_means_nm": dict(zip(cycles, means)),
            "safe_stop": rc == 1}


os.makedirs(OUT, exist_ok=True)
pilots_dir = f"{OUT}/pilots"
if os.path.isdir(pilots_dir):
    for f in os.listdir(pilots_dir):
        os.remove(os.path.join(pilots_dir, f))
ccp("make-pilot", "--population", str(N), "--seed", str(SEED), "-o", pilots_dir)
pilots = sorted(os.path.join(pilots_dir, f) for f in os.listdir(pilots_dir))
learn_full, transfer_full = no_early_stop(LEARN), no_early_stop(TRANSFER)
theta_a = f"{OUT}/theta-A.ron"

CONTROLLERS = ("dmp", "feedback", "ccp hand-set", "ccp alone", "ccp from A")
EXTRA = ("ccp A's Θ unchanged", "dmp, oscillator phase", "ccp hand-set, oscillator phase",
         "ccp alone, oscillator phase")


def pilot_work(p, after_a):
    """A pilot's sessions as (key, function) in the order of its results: those that need A's Θ
    wait for `after_a` (the reference's future) first; "ccp alone" waits for its learning."""
    name = os.path.basename(p)[:-4]
    alone, trans = f"{OUT}/{name}-alone.ron", f"{OUT}/{name}-from-A.ron"
    return [
        ("dmp", lambda: evaluate(p, *PAPER, "--controller", "dmp")),
        ("feedback", lambda: evaluate(p, *PAPER, "--controller", "feedback")),
        ("ccp hand-set", lambda: evaluate(p, *PAPER, "--controller", "ccp")),
        # Learning alone, then the two evaluations of its Θ, in one task (they need its file).
        ("learn alone", lambda: (learn(p, learn_full, alone),
                                 evaluate(p, "--config", TRANSFER, "--params", alone),
                                 evaluate(p, "--config", TRANSFER, "--params", alone, "--phase", "oscillator"))),
        ("learn from A", lambda: (after_a.result(), learn(p, transfer_full, trans, "--params", theta_a),
                                  evaluate(p, "--config", TRANSFER, "--params", trans))),
        ("ccp A's Θ unchanged", lambda: (after_a.result(), evaluate(p, "--config", TRANSFER, "--params", theta_a))),
        ("dmp, oscillator phase", lambda: evaluate(p, *PAPER, "--controller", "dmp", "--phase", "oscillator")),
        ("ccp hand-set, oscillator phase", lambda: evaluate(p, *PAPER, "--controller", "ccp", "--phase", "oscillator")),
    ]


with pool() as jobs:
    reference = jobs.submit(learn, "A", learn_full, theta_a)
    work = {os.path.basename(p)[:-4]: pilot_work(p, reference) for p in pilots}
    # What waits for A's Θ goes last, so that no worker waits while others could run.
    waits = ("learn from A", "ccp A's Θ unchanged")
    futures = {}
    for late in (False, True):
        for name, tasks in work.items():
            for key, task in tasks:
                if (key in waits) == late:
                    futures[name, key] = jobs.submit(task)
    ref = reference.result()
    print(f"reference: pilot A learned {LEARN_CYCLES} cycles from Θ = 0 ({time.time() - T0:.0f} s)", file=sys.stderr)
    res = {}
    for name, tasks in work.items():
        done = {key: futures[name, key].result() for key, _ in tasks}
        learned_alone, ccp_alone, ccp_alone_osc = done["learn alone"]
        _, learned_from_a, ccp_from_a = done["learn from A"]
        # The keys in the order of the serial study (population.json keeps it).
        r = {
            "dmp": done["dmp"],
            "feedback": done["feedback"],
            "ccp hand-set": done["ccp hand-set"],
            "learn alone": learned_alone,
            "learn from A": learned_from_a,
            "ccp alone": ccp_alone,
            "ccp from A": ccp_from_a,
            "ccp A's Θ unchanged": done["ccp A's Θ unchanged"][1],
            "dmp, oscillator phase": done["dmp, oscillator phase"],
            "ccp hand-set, oscillator phase": done["ccp hand-set, oscillator phase"],
            "ccp alone, oscillator phase": ccp_alone_osc,
        }
        for c in CONTROLLERS + EXTRA:
            r[c]["transition_ratio"] = r[c]["transition_peak_nm"] / r["dmp"]["transition_peak_nm"]
        res[name] = r
        print(f"{name}: done ({time.time() - T0:.0f} s)", file=sys.stderr)


def q(values):
    s = sorted(values)
    if len(s) == 1:
        return s[0], s[0], s[0]
    qs = statistics.quantiles(s, n=4, method="inclusive")
    return qs[0], statistics.median(s), qs[2]


def fmt(values, digits):
    lo, med, hi = q(values)
    return f"{med:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


names = list(res)
print(f"{N} pilots (`make-pilot --population {N} --seed {SEED}`), exoskeleton, evaluation walk "
      f"`{EVAL_WALK}` (sensor seed 1); learning {LEARN_CYCLES} cycles. Median [quartiles] over the pilots.\n")
print("| controller | transition torque / DMP-HIL's | transition peak, N·m | steady mean, N·m | nMSE | safe stops |")
print("|---|---|---|---|---|---|")
for c in CONTROLLERS + EXTRA:
    v = [res[n][c] for n in names]
    print(f"| {c} | {fmt([x['transition_ratio'] for x in v], 2)} | {fmt([x['transition_peak_nm'] for x in v], 1)} "
          f"| {fmt([x['steady_mean_nm'] for x in v], 2)} | {fmt([x['nmse'] for x in v], 4)} | {sum(x['safe_stop'] for x in v)} |")
print("\n| learning run | cycles to plateau (stays within 10 %) | first within 10 % | plateau mean |τ|, N·m | mean |τ| of the first 5 steady cycles, N·m | safe stops |")
print("|---|---|---|---|---|---|")
for c in ("learn alone", "learn from A"):
    v = [res[n][c] for n in names]
    print(f"| {c} | {fmt([x['cycles_to_plateau'] for x in v], 1)} | {fmt([x['cycles_to_first_within'] for x in v], 1)} | {fmt([x['plateau_nm'] for x in v], 2)} "
          f"| {fmt([x['first5_mean_nm'] for x in v], 2)} | {sum(x['safe_stop'] for x in v)} |")
for key in ("cycles_to_plateau", "cycles_to_first_within"):
    saved = [res[n]["learn alone"][key] - res[n]["learn from A"][key] for n in names]
    print(f"\nCycles saved by starting from A's Θ (alone − from A, {key}), per pilot: {saved}; median {statistics.median(saved)}.")
print(f"Pilot A (reference) learning alone: {ref['cycles_to_plateau']} cycles to plateau, plateau {ref['plateau_nm']:.2f} N·m.")
print(f"\n({time.time() - T0:.0f} s on this machine)")

json.dump({"kind": "ccp_population_study", "format_version": 1, "pilots": N, "seed": SEED,
           "learn_cycles": LEARN_CYCLES, "eval_walk": EVAL_WALK, "reference": ref, "results": res},
          open(f"{OUT}/population.json", "w"), indent=1)

# The figure: one panel per metric, a box (quartiles, median) and the pilots as dots per controller.
panels = [("transition torque / DMP-HIL's", "transition_ratio", CONTROLLERS),
          ("steady mean |τ|, N·m", "steady_mean_nm", CONTROLLERS),
          ("trajectory nMSE", "nmse", CONTROLLERS),
          ("cycles to plateau", "cycles_to_plateau", ("learn alone", "learn from A"))]
W, H, PAD = 300, 260, 40
svg = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{W * len(panels)}" height="{H + 70}" font-family="sans-serif" font-size="10">']
for i, (title, key, cs) in enumerate(panels):
    x0 = i * W
    vals = [[res[n][c][key] for n in names] for c in cs]
    top = max(max(v) for v in vals) * 1.1 or 1.0
    y = lambda v: PAD + (H - PAD) * (1 - v / top)
    svg.append(f'<text x="{x0 + W / 2}" y="15" text-anchor="middle" font-size="12">{title}</text>')
    svg.append(f'<line x1="{x0 + PAD}" y1="{PAD}" x2="{x0 + PAD}" y2="{H}" stroke="black"/>')
    for t in range(5):
        v = top * t / 4
        svg.append(f'<text x="{x0 + PAD - 4}" y="{y(v) + 3}" text-anchor="end">{v:.3g}</text>')
    step = (W - PAD - 10) / len(cs)
    for j, (c, v) in enumerate(zip(cs, vals)):
        cx = x0 + PAD + step * (j + 0.5)
        lo, med, hi = q(v)
        svg.append(f'<rect x="{cx - 12}" y="{y(hi)}" width="24" height="{max(y(lo) - y(hi), 1)}" fill="#cde" stroke="black"/>')
        svg.append(f'<line x1="{cx - 12}" y1="{y(med)}" x2="{cx + 12}" y2="{y(med)}" stroke="black" stroke-width="2"/>')
        for val in v:
            svg.append(f'<circle cx="{cx + 16}" cy="{y(val)}" r="2" fill="#c33"/>')
        svg.append(f'<text transform="translate({cx},{H + 8}) rotate(35)" font-size="9">{c}</text>')
svg.append("</svg>")
open(f"{OUT}/population.svg", "w").write("\n".join(svg))
