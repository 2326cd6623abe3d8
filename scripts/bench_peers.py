#!/usr/bin/env python3
"""`make bench-peers`: times ccp's DMP against two Python DMP libraries in one run.

The same work in each library, on the same data: one cycle of the shipped knee curve
(data/gait/schwartz2008_free.csv, knee_flexion_mean_deg, as ccp's `demonstration` resamples it,
period 1.1 s), 25 kernels, 1 kHz. Measured for each: the fit, a 1 s rollout (1000 steps), one
step, and the RMSE (degrees) of a 1 kHz reproduction of the whole cycle at the demonstration's
sample times. ccp is run first (`cargo run --release --example bench_peers`); its JSON output
carries the demonstration, so the peers are fitted to exactly the same samples.

Each time is the median over batches of the per-call wall time after a warm-up, as in
examples/bench_peers.rs. The table's ratios are peer time / ccp time (the fit against the ccp
solver of the same kind: ridge least squares for movement_primitives, per-kernel LWR for
pydmps).

Usage: bench_peers.py [--kernels 25] [--period 1.1] [--json OUT]
"""

import argparse
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time

import numpy as np

DT_S = 0.001
ROLLOUT_S = 1.0


def median_s(per_batch, batches, f):
    """Median over batches of the mean time (s) of one call of f in a batch."""
    for _ in range(per_batch):
        f()
    times = []
    for _ in range(batches):
        start = time.perf_counter()
        for _ in range(per_batch):
            f()
        times.append((time.perf_counter() - start) / per_batch)
    return statistics.median(times)


def rmse_deg(t_demo, y_demo, t_out, y_out):
    """RMSE of a reproduction sampled at t_out against the demonstration, both in degrees."""
    y = np.interp(t_demo, t_out, y_out)
    return float(np.sqrt(np.mean((y - y_demo) ** 2)))


def run_ccp(kernels, period):
    cargo = shlex.split(os.environ.get("CARGO", "cargo"))
    cmd = [*cargo, "run", "--release", "-q", "--example", "bench_peers", "--",
           "--kernels", str(kernels), "--period", str(period)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def bench_movement_primitives(t, y_deg, kernels, period):
    from movement_primitives.dmp import DMP

    def make():
        return DMP(n_dims=1, execution_time=period, dt=DT_S, n_weights_per_dim=kernels,
                   int_dt=DT_S)

    dmp = make()
    Y = y_deg[:, None]
    fit_s = median_s(20, 11, lambda: dmp.imitate(t, Y))
    dmp.imitate(t, Y)
    rollout_s = median_s(2, 7, lambda: dmp.open_loop(run_t=ROLLOUT_S))
    T, out = dmp.open_loop(run_t=t[-1])
    rmse = rmse_deg(t, y_deg, T, out[:, 0])

    dmp.reset()
    state = {"y": np.copy(dmp.start_y), "yd": np.zeros(1)}

    def step():
        if dmp.t > period:
            dmp.reset()
        state["y"], state["yd"] = dmp.step(state["y"], state["yd"])

    step_s = median_s(1000, 11, step)
    return {
        "library": "movement_primitives",
        "fit_kind": "ridge least squares (DMP.imitate)",
        "fit_s": fit_s, "rollout_s": rollout_s, "step_s": step_s, "rmse_deg": rmse,
        "rollout_includes": "DMP.open_loop(run_t=1.0): 1000 RK4 steps (the compiled "
                            "rk4-cython step), positions returned as an array",
    }


def bench_pydmps(t, y_deg, kernels, period):
    from pydmps.dmp_discrete import DMPs_discrete

    # pydmps runs its canonical time over [0, 1]; a step of DT_S/period in it is 1 ms of a
    # cycle lasting `period` (the same as its tau = 1/period, without its tau code path).
    dt = DT_S / period
    steps_cycle = int(round(period / DT_S))
    dmp = DMPs_discrete(n_dmps=1, n_bfs=kernels, dt=dt)
    dmp.timesteps = dmp.cs.timesteps = steps_cycle
    fit_s = median_s(5, 11, lambda: dmp.imitate_path(y_des=y_deg[None, :]))
    dmp.imitate_path(y_des=y_deg[None, :])
    steps = int(round(ROLLOUT_S / DT_S))
    rollout_s = median_s(2, 7, lambda: dmp.rollout(timesteps=steps))
    out, _, _ = dmp.rollout(timesteps=steps_cycle)
    y_out = np.concatenate([[y_deg[0]], out[:, 0]])
    t_out = np.arange(steps_cycle + 1) * DT_S
    rmse = rmse_deg(t, y_deg, t_out, y_out)

    dmp.reset_state()
    count = {"n": 0}

    def step():
        if count["n"] == steps_cycle:
            dmp.reset_state()
            count["n"] = 0
        dmp.step()
        count["n"] += 1

    step_s = median_s(1000, 11, step)
    return {
        "library": "pydmps",
        "fit_kind": "per-kernel LWR (imitate_path)",
        "fit_s": fit_s, "rollout_s": rollout_s, "step_s": step_s, "rmse_deg": rmse,
        "rollout_includes": "DMPs_discrete.rollout(timesteps=1000): 1000 Euler steps in "
                            "Python, positions, velocities and accelerations returned",
    }


def fmt_time(s):
    if s < 1e-6:
        return f"{s * 1e9:.0f} ns"
    if s < 1e-3:
        return f"{s * 1e6:.1f} µs"
    return f"{s * 1e3:.2f} ms"


def table(ccp, peers):
    rows = [
        "| library | fit | 1 s rollout at 1 kHz | one step | reproduction RMSE (°) | "
        "fit ratio | rollout ratio | step ratio |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for solver in ("ls", "lwr"):
        rows.append(f"| ccp ({solver}) | {fmt_time(ccp[f'fit_{solver}_s'])} | "
                    f"{fmt_time(ccp['rollout_s'])} | {fmt_time(ccp['step_s'])} | "
                    f"{ccp[f'rmse_{solver}_deg']:.4f} | 1 | 1 | 1 |")
    for solver in ("ls", "lwr"):
        rows.append(f"| ccp ({solver}), a following curve | "
                    f"{fmt_time(ccp[f'fit_{solver}_kept_s'])} | | | "
                    f"{ccp[f'rmse_{solver}_deg']:.4f} | | | |")
    for p in peers:
        same = ccp["fit_ls_s"] if p["library"] == "movement_primitives" else ccp["fit_lwr_s"]
        rows.append(
            f"| {p['library']} | {fmt_time(p['fit_s'])} | {fmt_time(p['rollout_s'])} | "
            f"{fmt_time(p['step_s'])} | {p['rmse_deg']:.4f} | {p['fit_s'] / same:.1f} | "
            f"{p['rollout_s'] / ccp['rollout_s']:.0f} | {p['step_s'] / ccp['step_s']:.0f} |")
    return "\n".join(rows)


def versions():
    from importlib.metadata import version
    cpu = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo")
                if line.startswith("model name")), platform.processor())
    libs = ", ".join(f"{p} {version(p)}" for p in ("movement_primitives", "pydmps", "numpy"))
    return f"Python {platform.python_version()}, {libs}; CPU: {cpu}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kernels", type=int, default=25)
    ap.add_argument("--period", type=float, default=1.1)
    ap.add_argument("--json", help="also write every measurement to this file")
    a = ap.parse_args()

    ccp = run_ccp(a.kernels, a.period)
    t = np.array(ccp["demo"]["t_s"])
    y_deg = np.array(ccp["demo"]["y_deg"])
    peers = [bench_movement_primitives(t, y_deg, a.kernels, a.period),
             bench_pydmps(t, y_deg, a.kernels, a.period)]

    print(f"{len(t)} samples, {a.kernels} kernels, period {a.period} s, 1 kHz; {versions()}")
    print()
    print(table(ccp, peers))
    print()
    print("- ccp: fit = dmp::fit (ls: ridge-guarded least squares, lwr: per-kernel LWR), "
          "from scratch; a following curve = dmp::Fitter::fit with the grid's features kept "
          "(what fit-dmp pays for every column after the first; the same weights); "
          "rollout = Integrator::reset + 1000 steps (exact discretisation), positions "
          "collected in a Vec; step = Integrator::step.")
    for p in peers:
        print(f"- {p['library']}: fit = {p['fit_kind']}; rollout = {p['rollout_includes']}.")
    print("- RMSE: each library's 1 kHz reproduction of the whole cycle at the "
          f"demonstration's {len(t)} sample times, in degrees.")
    if a.json:
        ccp.pop("demo")
        with open(a.json, "w") as f:
            json.dump({"ccp": ccp, "peers": peers, "versions": versions()}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
