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
