"""The CAN channels of a ccp session as the `mcap` package reads them: for each channel whose
topic starts with /can/, its metadata and how many frames of each direction and id it holds,
as JSON on standard output (`{"/can/left/frames": {"metadata": {...}, "frames": {"tx:100":
1501, ...}}}`). Messages are decoded by `session_values` (JSON, or protobuf through
`mcap-protobuf-support` from the file alone: none of ccp's code).

Usage: can_channels.py SESSION.mcap
"""

import json
import sys

from mcap.reader import make_reader

from session_values import Values


def main(path):
    values = Values()
    out = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not channel.topic.startswith("/can/"):
                continue
            v = values.value(schema, channel, message)
            c = out.setdefault(channel.topic, {"metadata": dict(channel.metadata), "frames": {}})
            key = f"{v['dir']}:{v['id']:03x}"
            c["frames"][key] = c["frames"].get(key, 0) + 1
    json.dump(out, sys.stdout, sort_keys=True)


if __name__ == "__main__":
    main(sys.argv[1])
