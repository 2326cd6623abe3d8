"""Reads a ccp session with Foxglove's Python `mcap` reader and checks its chunk compression.

usage: check_compression.py SESSION.mcap COMPRESSION

COMPRESSION is `zstd`, `lz4` or `none` (MCAP writes no compression as the empty string).
Requires every chunk record to name that compression, and every message to be read back
through the indexed reader (which decompresses each chunk: `lz4` and `zstandard` packages)
and through the stream reader (chunk CRCs checked), the same count both ways. Prints, as JSON, the chunk and
message counts. Exits with a message on stderr and status 1 otherwise.
"""

import json
import sys

from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader


def fail(message):
    print(f"check_compression: {message}", file=sys.stderr)
    sys.exit(1)


def main():
    if len(sys.argv) != 3:
        fail(__doc__)
    path, wanted = sys.argv[1], sys.argv[2]
    expected = {"zstd": "zstd", "lz4": "lz4", "none": ""}.get(wanted)
    if expected is None:
        fail(f"{wanted!r}: expected zstd, lz4 or none")
    chunks = 0
    streamed = 0
    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Chunk):
                chunks += 1
                if record.compression != expected:
                    fail(f"{path}: chunk {chunks} is {record.compression!r}, expected {expected!r}")
    with open(path, "rb") as f:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Message):
                streamed += 1
    with open(path, "rb") as f:
        indexed = sum(1 for _ in make_reader(f).iter_messages())
    if chunks == 0:
        fail(f"{path}: no chunk")
    if indexed != streamed:
        fail(f"{path}: {indexed} messages through the index, {streamed} streamed")
    print(json.dumps({"chunks": chunks, "messages": indexed}))


if __name__ == "__main__":
    main()
