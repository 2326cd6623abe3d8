"""Independent check of a block session against the default session of the same run.

usage: check_block_session.py BLOCK.mcap DEFAULT.mcap f64|f32

Reads both files with Foxglove's `mcap` reader and the `mcap-protobuf-support` decoder (which
builds each message class from the FileDescriptorSet stored in the file: none of ccp's code).
Requires the same topics in both; on every `/joint/<joint>/state` channel BLOCK.mcap's
`ccp.JointStateBlock` (f64) or `ccp.JointStateBlockF32` (f32) messages, expanded into their
ticks by the documented rule (`session_values.expand_block`), to give DEFAULT.mcap's joint
states one for one, and likewise `/pilot/truth`'s `ccp.PilotTruthBlock(F32)` its
`ccp.PilotTruth` messages (`expand_truth_block`): integers and the joint equal, every float the same double bit for bit
(f64), or the default's double rounded to the nearest f32 (f32; `struct` rounds as IEEE 754
does), NaN for NaN; and every other channel to hold the same messages (log time, sequence,
bytes).

Prints, as JSON, per channel the messages of BLOCK.mcap and the records they hold. Exits with
a message on stderr and status 1 at the first difference.
"""

import json
import math
import struct
import sys

from mcap.reader import make_reader
from session_values import BLOCK_SCHEMAS, TRUTH_BLOCK_SCHEMAS, Values, expand_block, expand_truth_block


def fail(message):
    print(f"check_block_session: {message}", file=sys.stderr)
    sys.exit(1)


def as_f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same_float(a, b, precision, where):
    """a: the block's value, b: the default's (None: NaN)."""
    if b is None or (isinstance(b, float) and math.isnan(b)):
        if not (a is None or (isinstance(a, float) and math.isnan(a))):
            fail(f"{where}: {a!r}, expected NaN")
        return
    want = as_f32(b) if precision == "f32" else float(b)
    if a is None or float(a).hex() != want.hex():
        fail(f"{where}: {a!r} against {want!r} (the default's {b!r})")


def same_value(a, b, precision, where):
    """a: a tick expanded from a block, b: the default's record (JSON twins)."""
    if isinstance(b, dict):
        if not isinstance(a, dict) or set(a) != set(b):
            fail(f"{where}: fields {sorted(a) if isinstance(a, dict) else a!r} against {sorted(b)}")
        for k, v in b.items():
            same_value(a[k], v, precision, f"{where}.{k}")
    elif isinstance(b, list):
        if not isinstance(a, list) or len(a) != len(b):
            fail(f"{where}: {a!r} against {b!r}")
        for i, (x, y) in enumerate(zip(a, b)):
            same_value(x, y, precision, f"{where}[{i}]")
    elif isinstance(b, float) or b is None:
        same_float(a, b, precision, where)
    elif a != b:
        fail(f"{where}: {a!r} against {b!r}")


def messages(path):
    """Per topic: (schema name, [(log time, sequence, value, data)])."""
    values = Values()
    out = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            entry = out.setdefault(channel.topic, (schema.name, []))
            value = values.value(schema, channel, message)
            entry[1].append((message.log_time, message.sequence, value, bytes(message.data)))
    return out


def main():
    if len(sys.argv) != 4 or sys.argv[3] not in ("f64", "f32"):
        fail("usage: check_block_session.py BLOCK.mcap DEFAULT.mcap f64|f32")
    block, default, precision = messages(sys.argv[1]), messages(sys.argv[2]), sys.argv[3]
    if sorted(block) != sorted(default):
        fail(f"topics {sorted(block)} against {sorted(default)}")
    k = 0 if precision == "f64" else 1
    counts = {}
    for topic, (schema, got) in block.items():
        ref_schema, ref = default[topic]
        blocked = topic.startswith("/joint/") or topic == "/pilot/truth"
        if blocked:
            want_schema, tick_schema, expand = {
                True: (TRUTH_BLOCK_SCHEMAS[k], "ccp.PilotTruth", expand_truth_block),
                False: (BLOCK_SCHEMAS[k], "ccp.JointState", expand_block),
            }[topic == "/pilot/truth"]
            if schema != want_schema or ref_schema != tick_schema:
                fail(f"{topic}: schemas {schema} and {ref_schema}, expected {want_schema} and {tick_schema}")
            ticks = []
            for log_time, _, value, _ in got:
                expanded = expand(value)
                if expanded[0]["t_ns"] != log_time:
                    fail(f"{topic}: block at log time {log_time} starts at {expanded[0]['t_ns']}")
                ticks.extend(expanded)
            if len(ticks) != len(ref):
                fail(f"{topic}: {len(ticks)} ticks in blocks, {len(ref)} joint states")
            for i, (tick, (_, _, r, _)) in enumerate(zip(ticks, ref)):
                same_value(tick, r, precision, f"{topic} tick {i}")
            counts[topic] = {"messages": len(got), "records": len(ticks)}
        else:
            if schema != ref_schema:
                fail(f"{topic}: schema {schema} against {ref_schema}")
            if [(t, s, d) for t, s, _, d in got] != [(t, s, d) for t, s, _, d in ref]:
                fail(f"{topic}: the messages differ")
            counts[topic] = {"messages": len(got), "records": len(got)}
    json.dump(counts, sys.stdout, sort_keys=True)
    print()


if __name__ == "__main__":
    main()
