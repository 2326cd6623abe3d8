"""What a user gets from `ccp run`: whole-process throughput and session size, side by side.

usage: bench_logging.py CCP OUTDIR [--repeat N] [--encoding E ...] [--compression C ...] [--case NAME ...] [--against OLD_CCP]

Runs the release `ccp` (CCP) as a user would, writing a real file into OUTDIR, for the knee
(`--protocol learning:300`), the exoskeleton (`--bus sim:hualex --protocol walk:free*130`) and
a whole online learning run of the knee (`--config data/config/knee-learn.ron --learn
--protocol learning:100`), from the repository root,
N times each (default 3) and for every session encoding and chunk compression given, each
encoding with each compression (an encoding or a compression is passed as `--encoding E` /
`--compression C` when it is asked for; with none asked for, `run`'s defaults, unnamed).
`--case NAME` (knee, exoskeleton, `knee, learning`) keeps only the cases named.
The encodings are `run --encoding`'s names: `protobuf`, `json`, and the block encodings
`protobuf-block`, `protobuf-block-f32` (`make bench-logging-block` compares those three).
`--against OLD_CCP` runs a second binary on the same cases, each repeat of the one right after
the other's, so that both sides see the same machine (the table gets a `binary` column).
Timed: the whole process, from exec to exit (start-up, the model fit, the loop, draining the
writer, `finish`, the rename), by the wall clock, and its CPU time (user + system, of the
process and its threads). From the session (read with the Python `mcap` package): the ticks
(`ccp_end.ticks`), the joints (`ccp.joints`), the control rate (`rate_hz` of `config_ron`),
so simulated seconds = ticks / rate and bytes per joint and tick = file size / (ticks × joints).

Prints a Markdown table (best and median of the N wall times, as × real time, CPU ms per
simulated second, file size, bytes per joint and tick) with the machine (nproc, CPU model,
clock, load average before and after), and writes it as JSON to OUTDIR/bench-logging.json.
"""

import json
import os
import pathlib
import platform
import re
import resource
import statistics
import subprocess
import sys
import time

from mcap.reader import make_reader

CASES = [
    ("knee", ["run", "--protocol", "learning:300"]),
    ("exoskeleton", ["run", "--bus", "sim:hualex", "--protocol", "walk:free*130"]),
    # A whole online learning run with its session, as README's learning figure is.
    (
        "knee, learning",
        ["run", "--config", "data/config/knee-learn.ron", "--learn", "--protocol", "learning:100"],
    ),
]


def machine():
    model, mhz = "?", "?"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            k, _, v = line.partition(":")
            if k.strip() == "Model name":
                model = v.strip()
    except OSError:
        pass
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("cpu MHz"):
                mhz = line.split(":")[1].strip()
                break
    except OSError:
        pass
    return {"nproc": os.cpu_count(), "cpu": model, "cpu_mhz": mhz, "kernel": platform.release()}


def session_facts(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    ticks = int(meta["ccp_end"]["ticks"])
    joints = len(json.loads(meta["ccp"]["joints"]))
    rate = float(re.search(r"rate_hz:\s*([0-9.eE+]+)", meta["ccp"]["config_ron"]).group(1))
    return ticks, joints, rate


def run_once(ccp, args, out):
    if out.exists():
        out.unlink()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([ccp, *args, "-o", str(out)], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        sys.exit(f"bench_logging: {' '.join(args)} failed ({p.returncode}):\n{p.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main():
    argv = sys.argv[1:]
    if len(argv) < 2:
        sys.exit(__doc__.strip().splitlines()[2])
    ccp, outdir = argv[0], pathlib.Path(argv[1])
    repeat, encodings, compressions, against, cases = 3, [], [], None, []
    rest = argv[2:]
    while rest:
        flag = rest.pop(0)
        if flag == "--repeat":
            repeat = int(rest.pop(0))
        elif flag == "--encoding":
            encodings.append(rest.pop(0))
        elif flag == "--compression":
            compressions.append(rest.pop(0))
        elif flag == "--against":
            against = rest.pop(0)
        elif flag == "--case":
            cases.append(rest.pop(0))
        else:
            sys.exit(f"bench_logging: unknown argument {flag}")
    name_enc, name_comp = bool(encodings), bool(compressions)
    encodings = encodings or ["default"]
    compressions = compressions or ["default"]
    formats = [(e, c) for e in encodings for c in compressions]
    outdir.mkdir(parents=True, exist_ok=True)
    binaries = [("new", ccp)] + ([("old", against)] if against else [])
    versions = {
        b: subprocess.run([path, "--version"], capture_output=True, text=True).stdout.strip()
        for b, path in binaries
    }
    version = "; ".join(f"{b}: {v}" for b, v in versions.items()) if against else versions["new"]
    m = machine()
    m["load_before"] = os.getloadavg()
    rows = []
    unknown = set(cases) - {name for name, _ in CASES}
    if unknown:
        sys.exit(f"bench_logging: unknown case {sorted(unknown)}; the cases are {[n for n, _ in CASES]}")
    for name, args in CASES:
        if cases and name not in cases:
            continue
        for enc, comp in formats:
            a = args + (["--encoding", enc] if name_enc else [])
            a += ["--compression", comp] if name_comp else []
            stem = f"{name.replace(', ', '-')}-{enc}-{comp}"
            outs = {b: outdir / f"{stem}{'-' + b if against else ''}.mcap" for b, _ in binaries}
            times = {b: [] for b, _ in binaries}
            for _ in range(repeat):
                for b, path in binaries:
                    times[b].append(run_once(path, a, outs[b]))
            for b, _ in binaries:
                out = outs[b]
                ticks, joints, rate = session_facts(out)
                sim_s = ticks / rate
                walls = sorted(w for w, _ in times[b])
                cpu = statistics.median(c for _, c in times[b])
                size = out.stat().st_size
                rows.append(
                    {
                        "binary": b,
                        "case": name,
                        "encoding": enc,
                        "compression": comp,
                        "command": "ccp " + " ".join(a) + f" -o {out.name}",
                        "simulated_s": sim_s,
                        "ticks": ticks,
                        "joints": joints,
                        "wall_s": walls,
                        "x_real_time_best": sim_s / walls[0],
                        "x_real_time_median": sim_s / statistics.median(walls),
                        "cpu_ms_per_sim_s": 1e3 * cpu / sim_s,
                        "bytes": size,
                        "bytes_per_joint_tick": size / (ticks * joints),
                    }
                )
    m["load_after"] = os.getloadavg()
    report = {"ccp": version, "machine": m, "repeat": repeat, "rows": rows}
    (outdir / "bench-logging.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"{version}; {m['nproc']} CPUs, {m['cpu']}, {m['cpu_mhz']} MHz; load average "
          f"{m['load_before'][0]:.1f} before, {m['load_after'][0]:.1f} after; {repeat} runs each")
    print()
    col = "| binary " if against else ""
    print(f"{col}| case | encoding | compression | simulated | wall, best / median | × real time, best / median | CPU per simulated s | file | B per joint and tick |")
    print(("|---" if against else "") + "|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cell = f"| {r['binary']} " if against else ""
        print(
            f"{cell}| {r['case']} | {r['encoding']} | {r['compression']} | {r['simulated_s']:.1f} s, {r['joints']} joints | "
            f"{r['wall_s'][0]:.2f} / {statistics.median(r['wall_s']):.2f} s | "
            f"{r['x_real_time_best']:.0f}× / {r['x_real_time_median']:.0f}× | "
            f"{r['cpu_ms_per_sim_s']:.1f} ms | {r['bytes'] / 1e6:.1f} MB | {r['bytes_per_joint_tick']:.0f} |"
        )
    print()
    for r in rows:
        if r["binary"] == "new":
            print(f"- `{r['command']}`")


if __name__ == "__main__":
    main()
