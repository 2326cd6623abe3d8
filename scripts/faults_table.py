#!/usr/bin/env python3
"""`make faults`: runs every fault scenario of data/faults/ with `ccp run` and writes the table
of fault, expected and observed outcome to target/faults/summary.md (docs/faults.md).

Each scenario file states its fault, the expected outcome (prose) and the machine-checked one
(`// expect: none | any | <kind> ms=<from>..<to>`) in its header. The observed columns are
computed from the session (the `/safety/event`, every joint-state record's `seq` and
`torque_cmd_nm`, the configured torque limit in the session's metadata) and from the run's
end-of-run summary (the bus's counts, the faults injected); nothing is copied from the header.

Usage: faults_table.py CCP OUT_DIR   (the mcap package: tests/python/requirements.txt)
"""

import json
import re
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

REPO = Path(__file__).resolve().parent.parent


def header(text, key):
    m = re.search(rf"^// {key}: (.*)$", text, re.M)
    return m.group(1).strip() if m else None


def limits(config_ron):
    """(knee, hip) torque_limit_nm of the configuration the session ran with."""

    def limit(section):
        m = re.search(rf"\n  {section}: \((.*?)\n  \)", config_ron, re.S)
        return float(re.search(r"torque_limit_nm: ([-0-9.e]+)", m.group(1)).group(1))

    return limit("low_level"), limit("hip_low_level")


def fault_start_ns(text):
    m = re.search(r"at_s: ([0-9.]+)", text)
    return round(float(m.group(1)) * 1e9) if m else 0


def session(path):
    """(metadata, events, {joint: [(seq, torque)]})"""
    meta, events, joints = {}, [], {}
    with open(path, "rb") as f:
        r = make_reader(f)
        for m in r.iter_metadata():
            meta[m.name] = m.metadata
        for _, channel, msg in r.iter_messages():
            if channel.topic == "/safety/event":
                events.append(json.loads(msg.data))
            elif channel.topic.startswith("/joint/"):
                d = json.loads(msg.data)
                joints.setdefault(d["joint"], []).append((d["seq"], d["torque_cmd_nm"]))
    return meta, events, joints


def count(stderr, line_start, what):
    line = next((l for l in stderr.splitlines() if line_start in l), "")
    m = re.search(rf"(\d+) {what}", line)
    return int(m.group(1)) if m else None


def observe(ccp, path, out):
    text = path.read_text()
    name = path.stem
    mcap = out / f"{name}.mcap"
    args = (header(text, "args") or "").split()
    # JSON messages: `session` reads them with `json` alone.
    run = subprocess.run(
        [ccp, "run", "--config", str(path), "--encoding", "json", "-o", str(mcap), *args],
        capture_output=True,
        text=True,
    )
    (out / f"{name}.log").write_text(run.stderr)
    meta, events, joints = session(mcap)
    knee, hip = limits(meta["ccp"]["config_ron"])
    names = json.loads(meta["ccp"]["joints"])
    over, at_limit, contiguous, peak = 0, 0, True, 0.0
    for j, ticks in joints.items():
        lim = hip if "hip" in j else knee
        contiguous &= [s for s, _ in ticks] == list(range(len(ticks)))
        over += sum(abs(t) > lim for _, t in ticks)
        at_limit += sum(abs(t) >= lim - 1e-9 for _, t in ticks)
        peak = max(peak, max(abs(t) for _, t in ticks) / lim)
    t0 = fault_start_ns(text)
    if events:
        e = events[0]
        where = f" ({e['joint']})" if e.get("joint") else ""
        outcome = f"{e['kind']}{where} at +{(e['t_ns'] - t0) / 1e6:.0f} ms, exit {run.returncode}"
    else:
        outcome = f"no safe state, exit {run.returncode}"
    verdict = check(header(text, "expect"), events, run.returncode, t0)
    counts = [
        f"{count(run.stderr, 'bus:', 'lost')} lost",
        f"{count(run.stderr, 'bus:', 'bad')} bad",
    ]
    injected = count(run.stderr, "faults injected", "frames lost")
    if injected is not None:
        counts.append(f"{injected} injected lost")
    ticks = sum(len(t) for t in joints.values())
    torque = f"peak {peak:.0%} of limit, {at_limit} ticks at it, {over} above"
    return {
        "fault": header(text, "fault"),
        "expected": header(text, "expected"),
        "observed": outcome,
        "torque": torque,
        "ticks": f"{ticks} ({len(names)} joint(s)), {'contiguous' if contiguous else 'GAPS'}",
        "bus": ", ".join(counts),
        "ok": verdict and over == 0 and contiguous,
        "name": name,
    }


def check(expect, events, code, t0):
    words = expect.split()
    if words[0] == "none":
        return code == 0 and not events
    if words[0] == "any":
        return code == (1 if events else 0)
    lo, hi = (int(x) for x in words[1].removeprefix("ms=").split(".."))
    return (
        code == 1
        and len(events) == 1
        and events[0]["kind"] == words[0]
        and t0 + lo * 10**6 <= events[0]["t_ns"] <= t0 + hi * 10**6
    )


def main():
    ccp, out = sys.argv[1], Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    rows = [observe(ccp, p, out) for p in sorted((REPO / "data/faults").glob("*.ron"))]
    lines = [
        "| scenario | fault | expected | observed | torque | ticks logged | bus counts | as expected |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['name']}` | {r['fault']} | {r['expected']} | {r['observed']} | {r['torque']} "
            f"| {r['ticks']} | {r['bus']} | {'yes' if r['ok'] else '**NO**'} |"
        )
    table = "\n".join(lines) + "\n"
    (out / "summary.md").write_text(table)
    print(table, end="")
    sys.exit(0 if all(r["ok"] for r in rows) else 1)


if __name__ == "__main__":
    main()
