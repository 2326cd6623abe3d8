"""A Foxglove WebSocket client, not ccp's code, for `ccp run --live` (tests/cli/live.rs).

usage: live_client.py ws://HOST:PORT TOPIC COUNT [TIMEOUT_S]

Connects with `websocket-client` and the subprotocol `foxglove.websocket.v1` (retrying until
the server is up, for at most TIMEOUT_S, default 30), reads `serverInfo` and `advertise`,
subscribes to TOPIC, decodes COUNT binary "message data" frames (opcode 1: subscription id
u32 LE, log time u64 LE ns, payload) as JSON, validates each against the JSON Schema the server
advertised for the channel, then closes the connection (the run goes on without it). A
protobuf channel (its schema a base64 FileDescriptorSet) is decoded by `mcap-protobuf-support`
from the advertised schema alone, laid out as its JSON twin (`session_values.py`) and validated
against the catalogue's JSON Schema of its name (`schemas/session/`).

Prints, as JSON: the server's name and capabilities, every advertised topic with its schema name
and encoding, and per received message its log time, `t_ns`, `seq` and `joint`.
Exits with a message on stderr and status 1 at the first problem.
"""

import base64
import json
import pathlib
import struct
import sys
import time

import jsonschema
import websocket
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from session_values import as_json

SCHEMA_DIR = pathlib.Path(__file__).resolve().parents[2] / "schemas" / "session"


def catalogue_schema(name):
    for path in SCHEMA_DIR.glob("*.json"):
        schema = json.loads(path.read_text())
        if schema.get("title") == name:
            return schema
    fail(f"no schema titled {name!r} in {SCHEMA_DIR}")


def fail(message):
    print(f"live_client: {message}", file=sys.stderr)
    sys.exit(1)


def connect(url, deadline):
    while True:
        try:
            return websocket.create_connection(
                url, subprotocols=["foxglove.websocket.v1"], timeout=10
            )
        except (ConnectionError, OSError, websocket.WebSocketException) as e:
            if time.monotonic() > deadline:
                fail(f"cannot connect to {url}: {e}")
            time.sleep(0.05)


def main():
    if len(sys.argv) not in (4, 5):
        fail(__doc__.strip().splitlines()[2])
    url, topic, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    timeout = float(sys.argv[4]) if len(sys.argv) == 5 else 30.0
    deadline = time.monotonic() + timeout
    ws = connect(url, deadline)
    if ws.subprotocol != "foxglove.websocket.v1":
        fail(f"the server chose subprotocol {ws.subprotocol!r}")
    info, channels, sub_id, schema, decode = None, {}, 7, None, json.loads
    received = []
    while len(received) < count:
        if time.monotonic() > deadline:
            fail(f"timed out with {len(received)} of {count} messages on {topic}")
        opcode, data = ws.recv_data()
        if opcode == websocket.ABNF.OPCODE_TEXT:
            msg = json.loads(data)
            if msg["op"] == "serverInfo":
                info = msg
            elif msg["op"] == "advertise":
                for c in msg["channels"]:
                    channels[c["topic"]] = c
                if topic in channels and schema is None:
                    c = channels[topic]
                    if c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema":
                        schema = json.loads(c["schema"])
                    elif c["encoding"] == "protobuf" and c["schemaEncoding"] == "protobuf":
                        fds = Schema(id=1, name=c["schemaName"], encoding="protobuf", data=base64.b64decode(c["schema"]))
                        decoder = DecoderFactory().decoder_for("protobuf", fds)
                        decode = lambda data, d=decoder: as_json(d(data))  # noqa: E731
                        schema = catalogue_schema(c["schemaName"])
                    else:
                        fail(f"{topic}: encoding {c['encoding']}, schema {c['schemaEncoding']}")
                    ws.send(
                        json.dumps(
                            {
                                "op": "subscribe",
                                "subscriptions": [{"id": sub_id, "channelId": c["id"]}],
                            }
                        )
                    )
        elif opcode == websocket.ABNF.OPCODE_BINARY:
            if data[0] != 1:
                continue
            sid, log_time = struct.unpack_from("<IQ", data, 1)
            if sid != sub_id:
                fail(f"message data for subscription {sid}, expected {sub_id}")
            value = decode(bytes(data[13:]))
            try:
                jsonschema.validate(value, schema)
            except jsonschema.ValidationError as e:
                fail(f"{topic}: message does not validate: {e.message}")
            received.append(
                {
                    "log_time": log_time,
                    "t_ns": value.get("t_ns"),
                    "seq": value.get("seq"),
                    "joint": value.get("joint"),
                }
            )
        elif opcode == websocket.ABNF.OPCODE_CLOSE:
            fail(f"the server closed the connection after {len(received)} messages")
    ws.close()
    if info is None:
        fail("no serverInfo")
    print(
        json.dumps(
            {
                "name": info["name"],
                "capabilities": info.get("capabilities", []),
                "channels": {
                    t: {"schemaName": c["schemaName"], "encoding": c["encoding"]}
                    for t, c in channels.items()
                },
                "messages": received,
            }
        )
    )


if __name__ == "__main__":
    main()
