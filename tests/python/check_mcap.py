"""Independent check of a cb log with the Python `mcap` package: every message decodes as JSON
and carries the required fields of its channel's JSON Schema. Prints `<topic> <count>` lines."""
import json
import sys
from collections import Counter

from mcap.reader import make_reader

counts = Counter()
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        assert channel.message_encoding == "json", channel.message_encoding
        assert schema.encoding == "jsonschema", schema.encoding
        s = json.loads(schema.data)
        m = json.loads(message.data)
        for key in s.get("required", []):
            assert key in m, f"{channel.topic}: missing {key}"
        counts[channel.topic] += 1
for topic, n in sorted(counts.items()):
    print(topic, n)
