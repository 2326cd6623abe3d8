"""The pilot's DBC sensors, encoded and decoded by cantools (not ours).

Reads a case JSON: {"dbc": path, "encode": [[message, {signal: value}], ...],
"decode": [[message, hex], ...]}. Prints one JSON line: {"encoded": [hex, ...] (the frames
cantools packs), "decoded": [{signal: value}, ...] (what cantools reads from our frames),
"ids": {message: frame_id}}.
"""

import json
import sys

import cantools

case = json.load(open(sys.argv[1]))
db = cantools.database.load_file(case["dbc"])
out = {"encoded": [], "decoded": [], "ids": {}}
for name, signals in case["encode"]:
    msg = db.get_message_by_name(name)
    # Signals not given are 0, as our encoder writes them.
    values = {s.name: 0 for s in msg.signals}
    values.update(signals)
    out["encoded"].append(msg.encode(values, scaling=True, strict=False).hex())
    out["ids"][name] = msg.frame_id
for name, data in case["decode"]:
    msg = db.get_message_by_name(name)
    out["decoded"].append(msg.decode(bytes.fromhex(data), decode_choices=False))
print(json.dumps(out))
