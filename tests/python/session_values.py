"""A ccp session's messages as the JSON values of the catalogue, whatever their encoding.

A JSON message is parsed as it is. A protobuf message is decoded by `mcap-protobuf-support`
from the FileDescriptorSet stored in the file (none of ccp's code) and laid out as its JSON
twin: every field by its name, a NaN as `null` (JSON has no NaN), an optional field that is
not set left out, a row message (`{v: [...]}`) as the list it stands for. So a protobuf
session can be checked against the same JSON Schemas (`schemas/session/*.json`).
"""

import json
import math

from google.protobuf.descriptor import FieldDescriptor
from mcap_protobuf.decoder import DecoderFactory


def _scalar(field, v):
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        d = as_json(v)
        if list(d) == ["v"] and isinstance(d["v"], list):
            return d["v"]
        return d
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


def _repeated(field):
    # `label` is gone from newer protobuf releases, `is_repeated` missing from older ones.
    if hasattr(field, "is_repeated"):
        return field.is_repeated
    return field.label == FieldDescriptor.LABEL_REPEATED


def as_json(msg):
    """A decoded protobuf message as the JSON value of the same record."""
    out = {}
    for f in msg.DESCRIPTOR.fields:
        if _repeated(f):
            out[f.name] = [_scalar(f, x) for x in getattr(msg, f.name)]
        elif f.has_presence and not msg.HasField(f.name):
            continue
        else:
            out[f.name] = _scalar(f, getattr(msg, f.name))
    return out


class Values:
    """`value(schema, channel, message)`: the message's JSON value (JSON or protobuf)."""

    def __init__(self):
        self._factory = DecoderFactory()
        self._decoders = {}

    def value(self, schema, channel, message):
        if channel.message_encoding == "json":
            return json.loads(message.data)
        if channel.message_encoding != "protobuf":
            raise ValueError(f"{channel.topic}: message encoding {channel.message_encoding!r}")
        decoder = self._decoders.get(channel.id)
        if decoder is None:
            decoder = self._factory.decoder_for("protobuf", schema)
            if decoder is None:
                raise ValueError(f"{channel.topic}: no protobuf decoder for schema {schema.name!r}")
            self._decoders[channel.id] = decoder
        return as_json(decoder(message.data))


BLOCK_SCHEMAS = ("ccp.JointStateBlock", "ccp.JointStateBlockF32")
TRUTH_BLOCK_SCHEMAS = ("ccp.PilotTruthBlock", "ccp.PilotTruthBlockF32")
_BLOCK_KEYS = ("t_ns", "seq", "joint", "dt_ns", "dseq", "cycle")
_U64 = 1 << 64


def expand_block(block):
    """A `ccp.JointStateBlock(F32)` value as the `ccp.JointState` values of its ticks
    (schemas/session.md): tick i takes the i-th entry of every column, its `t_ns` and `seq`
    summed from the deltas modulo 2^64; `torque_interaction_nm` only where the block has it."""
    n = len(block["dt_ns"])
    columns = [k for k in block if k not in _BLOCK_KEYS]
    for k in ["dseq", "cycle"] + columns:
        if len(block[k]) != n and not (k == "torque_interaction_nm" and not block[k]):
            raise ValueError(f"block at {block['t_ns']}: column {k} has {len(block[k])} entries, dt_ns {n}")
    ticks = []
    t, seq = block["t_ns"], block["seq"]
    for i in range(n):
        t = (t + block["dt_ns"][i]) % _U64
        seq = (seq + block["dseq"][i]) % _U64
        tick = {"t_ns": t, "seq": seq, "joint": block["joint"], "cycle": block["cycle"][i]}
        for k in columns:
            if block[k]:
                tick[k] = block[k][i]
        ticks.append(tick)
    return ticks


def expand_truth_block(block):
    """A `ccp.PilotTruthBlock(F32)` value as the `ccp.PilotTruth` values of its ticks: tick i
    at `t_ns` summed from the deltas, with the block's joints, each with its i-th entries."""
    n = len(block["dt_ns"])
    for j in block["joints"]:
        for k in ("theta_h_rad", "dtheta_h_rad_s"):
            if len(j[k]) != n:
                raise ValueError(f"truth block at {block['t_ns']}: {j['joint']}.{k} has {len(j[k])} entries, dt_ns {n}")
    ticks = []
    t = block["t_ns"]
    for i in range(n):
        t = (t + block["dt_ns"][i]) % _U64
        joints = [{"joint": j["joint"], "theta_h_rad": j["theta_h_rad"][i], "dtheta_h_rad_s": j["dtheta_h_rad_s"][i]} for j in block["joints"]]
        ticks.append({"t_ns": t, "joints": joints})
    return ticks
