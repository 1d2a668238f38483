"""Reads an MCAP file with the `mcap` Python package (an implementation independent of the
Rust crate that wrote it): every message of every channel, decompressed, counted by topic.
Prints the counts as JSON. Exit 3 if the package is not installed, 1 if the file is bad."""
import json
import sys

try:
    from mcap.reader import make_reader
except ImportError as e:
    print(f"the mcap Python package is not installed ({e}); pip install mcap", file=sys.stderr)
    sys.exit(3)

counts = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        if schema is None:
            print(f"channel {channel.topic} has no schema", file=sys.stderr)
            sys.exit(1)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
print(json.dumps(counts))
