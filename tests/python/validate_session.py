"""Independent check of a ccp session with Foxglove's Python `mcap` reader and `jsonschema`.

usage: validate_session.py FILE.mcap SCHEMA_DIR

Reads the file twice: once through the summary section and chunk indexes (SeekingReader), once
front to back as a pipe with every CRC checked (NonSeekingReader), and requires both to give
the same messages. Every channel must use JSON messages with a `jsonschema` schema equal, byte
for byte, to the file in SCHEMA_DIR whose `title` is the schema name, or protobuf messages with
a `protobuf` schema (a FileDescriptorSet) of that name, decoded by `mcap-protobuf-support` and
laid out as their JSON twins (`session_values.py`); every message must validate against the
JSON Schema, carry its log time as `t_ns`, and (joint states) name the joint of its
topic. The `ccp` metadata record must hold the documented keys. A block session
(`run --encoding protobuf-block`, `protobuf-block-f32`: `format_version` 2, `encoding` naming
it) has its joint states as `ccp.JointStateBlock(F32)` messages and its pilot truth as
`ccp.PilotTruthBlock(F32)`: each block is validated against its own schema, then expanded
into its ticks (`session_values.expand_block`, `expand_truth_block`), and every tick is
validated against `ccp.JointState`'s (`ccp.PilotTruth`'s) schema and checked as a message of
one record would be (after the whole file is read: a block's later ticks can follow a safety
event that comes after the block's log time).

The schemas let every physical field be `number|null` (a NaN is written as null), so a session
of nulls would conform; the values are checked too (`ValueChecks`): on every channel the log
time never goes back; a joint's `seq` counts up by one from tick to tick (a gap is a dropped
record, which the end record must count) and its `cycle` never goes back; every physical field
of a joint state and of the pilot's truth is a number (finite) as long as the sensors were
healthy, that is before the first fault the run's configuration injects (`faults`, each with its
`at_s`) and before the first safety event that is not an operator's signal (from then on a NaN
or a saturated value of the faulty sensor is what is recorded); the strap torque is absent or a number; the
values are in the range a lower-limb joint can have (angles within ±π rad, velocities within
±60 rad/s, torques within ±500 N·m, the phase in [0, 1], the cost ≥ 0).

Prints, as JSON, the message counts per channel, the metadata records and the attachments
(media type, size).
Exits with a message on stderr and status 1 at the first problem.
"""

import hashlib
import io
import json
import pathlib
import re
import sys

import jsonschema
from mcap.reader import NonSeekingReader, SeekingReader
from session_values import BLOCK_SCHEMAS, TRUTH_BLOCK_SCHEMAS, Values, expand_block, expand_truth_block

REQUIRED_CCP_KEYS = {"format_version", "toolkit_version", "joints", "config_ron"}


def fail(message):
    print(f"validate_session: {message}", file=sys.stderr)
    sys.exit(1)


class Pipe(io.RawIOBase):
    """A file that cannot seek, so that the reader must take it as a stream."""

    def __init__(self, f):
        self._f = f

    def readable(self):
        return True

    def seekable(self):
        return False

    def readinto(self, b):
        data = self._f.read(len(b))
        b[: len(data)] = data
        return len(data)


def load_schemas(schema_dir):
    by_title = {}
    for path in sorted(pathlib.Path(schema_dir).glob("*.json")):
        raw = path.read_bytes()
        schema = json.loads(raw)
        jsonschema.Draft202012Validator.check_schema(schema)
        by_title[schema["title"]] = (path.name, raw)
    return by_title


def validators_for(channels, schemas, reference):
    """One validator per channel id: the schema embedded in the file (JSON), or the catalogue's
    schema of the protobuf message's name."""
    validators = {}
    for cid, channel in channels.items():
        expected = {"json": "jsonschema", "protobuf": "protobuf"}.get(channel.message_encoding)
        if expected is None:
            fail(f"{channel.topic}: message encoding {channel.message_encoding!r}, expected 'json' or 'protobuf'")
        schema = schemas.get(channel.schema_id)
        if schema is None or schema.encoding != expected:
            fail(f"{channel.topic}: no {expected} schema")
        if schema.name not in reference:
            fail(f"{channel.topic}: schema {schema.name!r} has no file in the schema directory")
        file_name, raw = reference[schema.name]
        if expected == "jsonschema" and bytes(schema.data) != raw:
            fail(f"{channel.topic}: the embedded schema {schema.name} differs from {file_name}")
        validators[cid] = jsonschema.Draft202012Validator(json.loads(raw))
    return validators


def check_message(values, schema, channel, validator, message):
    try:
        value = values.value(schema, channel, message)
    except Exception as e:  # a JSON or a protobuf decoding error, whichever its kind
        fail(f"{channel.topic}: message at {message.log_time} does not decode: {e}")
    errors = sorted(validator.iter_errors(value), key=str)
    if errors:
        fail(f"{channel.topic}: message at {message.log_time}: {errors[0].message}")
    if value["t_ns"] != message.log_time:
        fail(f"{channel.topic}: t_ns {value['t_ns']} differs from the log time {message.log_time}")
    if channel.topic.startswith("/joint/"):
        joint = channel.topic[len("/joint/") : -len("/state")]
        if value["joint"] != joint:
            fail(f"{channel.topic}: message names joint {value['joint']!r}")
    return value


# Physical fields of a joint state and the range each must be in while the sensors are healthy.
ANGLE = (-3.1416, 3.1416)
VELOCITY = (-60.0, 60.0)
TORQUE = (-500.0, 500.0)
JOINT_STATE_RANGES = {
    "phase": (0.0, 1.0),
    "theta_e_rad": ANGLE,
    "dtheta_e_rad_s": VELOCITY,
    "theta_h_meas_rad": ANGLE,
    "dtheta_h_meas_rad_s": VELOCITY,
    "y_rad": ANGLE,
    "dy_rad_s": VELOCITY,
    "coupling": TORQUE,
    "torque_cmd_nm": TORQUE,
    "cost": (0.0, float("inf")),
}
OPTIONAL_RANGES = {"torque_interaction_nm": TORQUE}
TRUTH_RANGES = {"theta_h_rad": ANGLE, "dtheta_h_rad_s": VELOCITY}


def in_range(value, lo, hi):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and lo <= value <= hi


def first_injected_fault_ns(ccp):
    """The time of the first fault the recorded configuration injects, ns (None: none)."""
    config = ccp.get("config_ron", "")
    times = [float(t) for t in re.findall(r"\bat_s:\s*([-+0-9.eE]+)", config)]
    return round(min(times) * 1e9) if times else None


class ValueChecks:
    """The checks of the values the schemas cannot make, over the messages in log-time order."""

    def __init__(self, injected_fault_ns):
        self.last_time = {}
        self.last_seq = {}
        self.last_cycle = {}
        self.gaps = 0
        self.fault_ns = None
        self.injected_fault_ns = injected_fault_ns

    def see(self, topic, value, log_time):
        if log_time < self.last_time.get(topic, 0):
            fail(f"{topic}: log time {log_time} is before the previous message's {self.last_time[topic]}")
        self.last_time[topic] = log_time
        if topic == "/safety/event" and value["kind"] != "signal" and self.fault_ns is None:
            self.fault_ns = value["t_ns"]
        if topic.startswith("/joint/"):
            self.joint_state(topic, value)
        elif topic == "/pilot/truth" and self.healthy(value["t_ns"]):
            for entry in value["joints"]:
                self.ranges(topic, value, entry, TRUTH_RANGES, entry.get("joint"))

    def healthy(self, t_ns):
        injected = self.injected_fault_ns is not None and t_ns >= self.injected_fault_ns
        return not injected and (self.fault_ns is None or t_ns < self.fault_ns)


    def joint_state(self, topic, value):
        seq, cycle = value["seq"], value["cycle"]
        if topic in self.last_seq:
            step = seq - self.last_seq[topic]
            if step < 1:
                fail(f"{topic}: seq {seq} after {self.last_seq[topic]}: not counting up")
            self.gaps += step - 1
            if cycle < self.last_cycle[topic]:
                fail(f"{topic}: seq {seq}: cycle {cycle} after {self.last_cycle[topic]}")
        self.last_seq[topic], self.last_cycle[topic] = seq, cycle
        if self.healthy(value["t_ns"]):
            self.ranges(topic, value, value, JOINT_STATE_RANGES, f"seq {seq}")
            present = {k: r for k, r in OPTIONAL_RANGES.items() if k in value}
            self.ranges(topic, value, value, present, f"seq {seq}")

    def ranges(self, topic, message, fields, ranges, where):
        for field, (lo, hi) in ranges.items():
            v = fields.get(field)
            if not in_range(v, lo, hi):
                what = "null (not finite)" if v is None else repr(v)
                fail(
                    f"{topic}: message at t_ns {message['t_ns']} ({where}): {field} is {what}, "
                    f"expected a number in [{lo}, {hi}] while the sensors are healthy"
                )


def indexed_pass(path, reference, injected_fault_ns):
    with open(path, "rb") as f:
        reader = SeekingReader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            fail("no summary section")
        validators = validators_for(summary.channels, summary.schemas, reference)
        counts = {c.topic: 0 for c in summary.channels.values()}
        values = ValueChecks(injected_fault_ns)
        decode = Values()
        tick_schema = {
            name: jsonschema.Draft202012Validator(json.loads(reference[name][1]))
            for name in ("ccp.JointState", "ccp.PilotTruth")
        }
        blocks = []
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            value = check_message(decode, schema, channel, validators[channel.id], message)
            if schema.name in BLOCK_SCHEMAS + TRUTH_BLOCK_SCHEMAS:
                blocks.append((channel.topic, schema.name in TRUTH_BLOCK_SCHEMAS, value))
            else:
                values.see(channel.topic, value, message.log_time)
            counts[channel.topic] += 1
        for topic, truth, block in blocks:
            try:
                ticks = expand_truth_block(block) if truth else expand_block(block)
            except ValueError as e:
                fail(f"{topic}: {e}")
            validator = tick_schema["ccp.PilotTruth" if truth else "ccp.JointState"]
            for tick in ticks:
                errors = sorted(validator.iter_errors(tick), key=str)
                if errors:
                    fail(f"{topic}: tick at {tick['t_ns']} of the block at {block['t_ns']}: {errors[0].message}")
                values.see(topic, tick, tick["t_ns"])
        stats = summary.statistics
        for cid, channel in summary.channels.items():
            if stats.channel_message_counts.get(cid, 0) != counts[channel.topic]:
                fail(f"{channel.topic}: statistics say {stats.channel_message_counts.get(cid)}, read {counts[channel.topic]}")
        return counts, values.gaps


def linear_pass(path):
    with open(path, "rb") as f:
        reader = NonSeekingReader(io.BufferedReader(Pipe(f)), validate_crcs=True)
        counts = {}
        for _schema, channel, _message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        return counts


def metadata_and_attachments(path):
    with open(path, "rb") as f:
        reader = SeekingReader(f, validate_crcs=True)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {
            a.name: {"media_type": a.media_type, "bytes": len(a.data), "sha256": hashlib.sha256(a.data).hexdigest()}
            for a in reader.iter_attachments()
        }
    ccp = metadata.get("ccp")
    if ccp is None:
        fail("no `ccp` metadata record")
    missing = REQUIRED_CCP_KEYS - ccp.keys()
    if missing:
        fail(f"the `ccp` metadata lacks {sorted(missing)}")
    expected = {None: "1", "protobuf-block": "2", "protobuf-block-f32": "2"}.get(ccp.get("encoding"))
    if expected is None:
        fail(f"encoding {ccp['encoding']!r}, expected protobuf-block or protobuf-block-f32")
    if ccp["format_version"] != expected:
        fail(f"format_version {ccp['format_version']!r}, expected {expected!r}")
    joints = json.loads(ccp["joints"])
    if not (isinstance(joints, list) and joints and all(isinstance(j, str) for j in joints)):
        fail(f"joints {ccp['joints']!r} is not a list of names")
    return metadata, attachments


def main():
    if len(sys.argv) != 3:
        fail("usage: validate_session.py FILE.mcap SCHEMA_DIR")
    path, schema_dir = sys.argv[1], sys.argv[2]
    reference = load_schemas(schema_dir)
    metadata, attachments = metadata_and_attachments(path)
    counts, gaps = indexed_pass(path, reference, first_injected_fault_ns(metadata["ccp"]))
    linear = linear_pass(path)
    if {t: n for t, n in counts.items() if n} != linear:
        fail(f"the indexed read {counts} and the linear read {linear} differ")
    end = metadata.get("ccp_end", {})
    if gaps and int(end.get("records_dropped", "0")) == 0:
        fail(f"{gaps} gaps in the joint states' seq, but the end record counts no dropped record")
    json.dump({"channels": counts, "metadata": metadata, "attachments": attachments}, sys.stdout, sort_keys=True)
    print()


if __name__ == "__main__":
    main()
