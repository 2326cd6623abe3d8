"""Independent check of `ccp export`: rebuilds the table from the session with Foxglove's
Python `mcap` reader and compares it, cell for cell, with the CSV read by Python's `csv` module.

    check_export.py SESSION.mcap TABLE.csv [JOINT]

Without JOINT the table is the wide one (every joint, columns `<joint>_<field>`); with it, that
joint alone (columns `<field>`). Expected: one row per distinct log time of the joint states
and pilot truth (in time order), `t_s` = t_ns / 1e9 written exactly, every number equal to the
JSON value (null and NaN as `NaN`, an absent strap torque as an empty cell), the gait events
(`heel_strike_left`, ...) and safety events (`kind` or `kind(joint)`) on the row of their time,
`safe_state` from the first safety event on, and `t_unix_s` = start_utc + t when the session
has a `start_utc`. Prints a JSON report (rows, cells compared, events); exits 1 at the first
difference.
"""

import csv
import datetime
import json
import math
import sys
from collections import defaultdict

from mcap.reader import NonSeekingReader
from session_values import Values

STATE_FIELDS = [
    ("cycle", "cycle"),
    ("phase", "phase"),
    ("theta_e_rad", "theta_e_rad"),
    ("dtheta_e_rad_s", "dtheta_e_rad_s"),
    ("theta_h_meas_rad", "theta_h_meas_rad"),
    ("dtheta_h_meas_rad_s", "dtheta_h_meas_rad_s"),
    ("y_rad", "y_rad"),
    ("dy_rad_s", "dy_rad_s"),
    ("coupling_nm", "coupling"),
    ("torque_cmd_nm", "torque_cmd_nm"),
    ("torque_interaction_nm", "torque_interaction_nm"),
    ("cost", "cost"),
]


def fail(message):
    print(f"check_export: {message}", file=sys.stderr)
    sys.exit(1)


def read_session(path, only):
    rows = defaultdict(lambda: {"state": {}, "truth": {}, "gait": [], "safety": []})
    ccp, truth_channel = {}, False
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        for record in reader.iter_metadata():
            if record.name == "ccp":
                ccp = dict(record.metadata)
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        decode = Values()
        for schema, channel, message in reader.iter_messages():
            topic, t = channel.topic, message.log_time
            if topic in ("/pilot/truth", "/gait/event", "/safety/event") or topic.startswith("/joint/"):
                value = decode.value(schema, channel, message)
            if topic == "/pilot/truth":
                truth_channel = True
            if topic.startswith("/joint/"):
                if only is None or value["joint"] == only:
                    rows[t]["state"][value["joint"]] = value
            elif topic == "/pilot/truth":
                for j in value["joints"]:
                    if only is None or j["joint"] == only:
                        rows[t]["truth"][j["joint"]] = j
            elif topic == "/gait/event":
                rows[t]["gait"].append(f'{value["kind"]}_{value["foot"]}')
            elif topic == "/safety/event":
                text = value["kind"] if value.get("joint") is None else f'{value["kind"]}({value["joint"]})'
                rows[t]["safety"].append((text, value["safe_state"]))
    return ccp, truth_channel, rows


def number_cell(value):
    if value is None:
        return "NaN"
    return value


def same(cell, expected, where):
    if expected == "":
        if cell != "":
            fail(f"{where}: {cell!r}, expected an empty cell")
        return
    if expected == "NaN" or (isinstance(expected, float) and math.isnan(expected)):
        if not math.isnan(float(cell)):
            fail(f"{where}: {cell!r}, expected NaN")
        return
    if float(cell) != float(expected):
        fail(f"{where}: {cell!r}, expected {expected!r}")


def main():
    session, table = sys.argv[1], sys.argv[2]
    only = sys.argv[3] if len(sys.argv) > 3 else None
    ccp, truth, rows = read_session(session, only)
    joints = json.loads(ccp["joints"]) if only is None else [only]
    start = ccp.get("start_utc")
    start_ns = None
    if start is not None:
        when = datetime.datetime.strptime(start, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=datetime.timezone.utc)
        start_ns = (int(when.replace(microsecond=0).timestamp()) * 10**9) + when.microsecond * 1000
    prefix = (lambda j, f: f"{j}_{f}") if only is None else (lambda j, f: f)
    with open(table, newline="") as f:
        lines = list(csv.DictReader(f))
    if len(lines) != len(rows):
        fail(f"{len(lines)} rows, expected {len(rows)}")
    cells, safe_state, events = 0, "", 0
    for line, t in zip(lines, sorted(rows)):
        row = rows[t]
        where = f"t = {t} ns"
        if line["t_s"] != f"{t // 10**9}.{t % 10**9:09d}":
            fail(f"{where}: t_s {line['t_s']!r}")
        if start_ns is not None:
            u = start_ns + t
            if line["t_unix_s"] != f"{u // 10**9}.{u % 10**9 // 1000:06d}":
                fail(f"{where}: t_unix_s {line['t_unix_s']!r}, start_utc {start}")
        elif "t_unix_s" in line:
            fail("a t_unix_s column without start_utc")
        for j in joints:
            state = row["state"].get(j)
            for column, field in STATE_FIELDS:
                if state is None:
                    expected = ""
                elif field == "torque_interaction_nm" and field not in state:
                    expected = ""
                else:
                    expected = number_cell(state[field])
                same(line[prefix(j, column)], expected, f"{where}: {prefix(j, column)}")
                cells += 1
            if truth:
                entry = row["truth"].get(j)
                for column, field in (("theta_h_true_rad", "theta_h_rad"), ("dtheta_h_true_rad_s", "dtheta_h_rad_s")):
                    expected = "" if entry is None else number_cell(entry[field])
                    same(line[prefix(j, column)], expected, f"{where}: {prefix(j, column)}")
                    cells += 1
        if line["gait_event"] != ";".join(row["gait"]):
            fail(f"{where}: gait_event {line['gait_event']!r}, expected {row['gait']!r}")
        if line["safety_event"] != ";".join(s for s, _ in row["safety"]):
            fail(f"{where}: safety_event {line['safety_event']!r}, expected {row['safety']!r}")
        if row["safety"] and not safe_state:
            safe_state = row["safety"][0][1]
        if line["safe_state"] != safe_state:
            fail(f"{where}: safe_state {line['safe_state']!r}, expected {safe_state!r}")
        events += len(row["gait"]) + len(row["safety"])
    print(json.dumps({"rows": len(lines), "cells": cells, "events": events, "start_utc": start}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
