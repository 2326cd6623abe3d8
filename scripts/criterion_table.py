"""The criterion benchmarks of one sitting as a Markdown table.

usage: criterion_table.py CRITERION_DIR [--since UNIX_SECONDS]

Reads every `<group>/<function>/new/estimates.json` (and its `benchmark.json` for the name)
under CRITERION_DIR (criterion's output, `target/criterion`) and prints one row per benchmark:
its full id, the median with its 95 % confidence interval, and, where the benchmark is a
simulated second of the closed loop (`sim_*_one_simulated_second/*`), that as × real time.
With `--since`, only the benchmarks whose estimates were written after that time (the ones
this sitting ran; criterion keeps older results of benchmarks not run again) are listed, and
the count of older ones left out is said.
"""

import json
import pathlib
import sys


def fmt_ns(ns):
    if ns < 1e3:
        return f"{ns:.1f} ns"
    if ns < 1e6:
        return f"{ns / 1e3:.2f} µs"
    if ns < 1e9:
        return f"{ns / 1e6:.2f} ms"
    return f"{ns / 1e9:.2f} s"


def main(argv):
    if not argv or argv[0].startswith("-"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    root = pathlib.Path(argv[0])
    since = None
    if len(argv) == 3 and argv[1] == "--since":
        try:
            since = float(argv[2])
        except ValueError:
            print(f"criterion_table.py: --since `{argv[2]}`: expected seconds since the epoch", file=sys.stderr)
            return 2
    elif len(argv) != 1:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    if not root.is_dir():
        print(f"criterion_table.py: {root}: no such directory (run the benchmarks first)", file=sys.stderr)
        return 2
    rows, older = [], 0
    for est in sorted(root.glob("**/new/estimates.json")):
        if since is not None and est.stat().st_mtime < since:
            older += 1
            continue
        bench = est.parent / "benchmark.json"
        try:
            name = json.loads(bench.read_text())["full_id"]
        except (OSError, KeyError, json.JSONDecodeError):
            name = str(est.parent.parent.relative_to(root))
        med = json.loads(est.read_text())["median"]
        ns = med["point_estimate"]
        ci = med["confidence_interval"]
        real = ""
        if "_one_simulated_second/" in name:
            real = f"{1e9 / ns:,.0f}×"
        rows.append((name, fmt_ns(ns), f"{fmt_ns(ci['lower_bound'])} – {fmt_ns(ci['upper_bound'])}", real))
    print("| benchmark | median | 95 % interval | × real time |")
    print("|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    if older:
        print()
        print(f"({older} older results under {root} not from this sitting left out.)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
