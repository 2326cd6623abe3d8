"""Checks that the wire format is what schemas/ccp_node.dbc says, independently of our codec.

    check_dbc.py DBC --rust FRAMES.jsonl --emit OUT.jsonl [--per-message N] [--seed S]

FRAMES.jsonl holds frames written by the Rust encoder, one JSON object a line:
{"id": 384, "data": "<hex>", "signals": {"Angle": 0.1234, ...}} with the physical value of
every signal of the message (CRC and counter included). Each frame is decoded with cantools
and every signal must be within one LSB (the DBC's factor) of the stated value; the frame must
pass the E2E profile 1 check of the autosar-e2e package with its CAN id as data ID; the
signals listed must be exactly the DBC's; and every message of the DBC must occur.

Then N frames per DBC message are encoded with cantools from random in-range physical values,
protected with autosar-e2e, and written to OUT.jsonl in the same form, for the Rust decoder
to read back. Exits 1 with a list of problems if any check fails.
"""

import argparse
import json
import random
import sys

import cantools
from e2e import p01


def load_frames(path):
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def check_frame(db, n, frame, problems):
    where = f"rust frame {n} (id 0x{frame['id']:03X})"
    try:
        msg = db.get_message_by_frame_id(frame["id"])
    except KeyError:
        problems.append(f"{where}: id not in the DBC")
        return None
    data = bytes.fromhex(frame["data"])
    if len(data) != msg.length:
        problems.append(f"{where}: {len(data)} bytes, the DBC says {msg.length} for {msg.name}")
        return msg
    if not p01.e2e_p01_check(bytearray(data), frame["id"]):
        problems.append(f"{where}: fails the E2E profile 1 check of autosar-e2e")
    names = {s.name for s in msg.signals}
    if set(frame["signals"]) != names:
        problems.append(f"{where}: signals {sorted(frame['signals'])}, the DBC has {sorted(names)}")
    decoded = msg.decode(data, decode_choices=False, scaling=True)
    for name, expected in frame["signals"].items():
        if name not in decoded:
            continue
        lsb = msg.get_signal_by_name(name).scale
        if abs(decoded[name] - expected) > lsb * (1 + 1e-9):
            problems.append(f"{where}: {msg.name}.{name} decodes to {decoded[name]}, expected {expected} (LSB {lsb})")
    return msg


def random_value(rng, sig):
    if sig.choices:
        return int(rng.choice(sorted(int(k) for k in sig.choices)))
    if sig.name == "Counter":
        return rng.randint(0, 14)
    if sig.scale == 1:
        return rng.randint(int(sig.minimum), int(sig.maximum))
    return rng.uniform(sig.minimum, sig.maximum)


def emit(db, path, per_message, seed):
    rng = random.Random(seed)
    lines = []
    for msg in db.messages:
        for _ in range(per_message):
            values = {s.name: random_value(rng, s) for s in msg.signals}
            values["Crc"] = 0
            data = bytearray(msg.encode(values, scaling=True, strict=True))
            p01.e2e_p01_protect(data, msg.frame_id, increment_counter=False)
            values["Crc"] = data[0]
            lines.append(json.dumps({"id": msg.frame_id, "data": data.hex(), "signals": values}))
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return len(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dbc")
    parser.add_argument("--rust", required=True, help="frames written by the Rust encoder")
    parser.add_argument("--emit", required=True, help="where to write frames encoded with cantools")
    parser.add_argument("--per-message", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    db = cantools.database.load_file(args.dbc, strict=True)
    problems = []
    seen = set()
    frames = load_frames(args.rust)
    for n, frame in enumerate(frames, 1):
        msg = check_frame(db, n, frame, problems)
        if msg is not None:
            seen.add(msg.frame_id)
    for msg in db.messages:
        if msg.frame_id not in seen:
            problems.append(f"{msg.name} (id 0x{msg.frame_id:03X}) is in the DBC but no Rust frame has it")
    if problems:
        print(f"{len(problems)} problems:", file=sys.stderr)
        for p in problems[:50]:
            print("  " + p, file=sys.stderr)
        sys.exit(1)
    written = emit(db, args.emit, args.per_message, args.seed)
    print(f"checked {len(frames)} Rust frames of {len(db.messages)} messages; wrote {written} cantools frames")


if __name__ == "__main__":
    main()
