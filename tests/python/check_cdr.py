"""Independent check of a CDR log against the JSON log of the same samples: the Python `mcap`
package with the `mcap-ros2-support` decoder reads every message of CDR.mcap from its `ros2msg`
schema alone, and each must equal, field by field, the message at the same place of the same
channel in JSON.mcap (a 2-D JSON array is the flat ROS array row-major; JSON's null is NaN).

Prints `<topic> <count>` per channel; exits non-zero (an assertion) on the first difference.
Channels whose name ends with one of SKIP (comma separated) are left out: the loggers' own
heartbeats and progress, which two loggers see at different moments.
usage: check_cdr.py CDR.mcap JSON.mcap [SKIP]"""
import json
import os
import math
import sys
from collections import defaultdict

from mcap.reader import make_reader

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ros2_plain import plain  # noqa: E402
from mcap_ros2.decoder import DecoderFactory




def flat(v):
    if isinstance(v, list) and v and isinstance(v[0], list):
        return [x for row in v for x in flat(row)]
    return v


def same(a, b, where):
    """a: from CDR, b: from JSON."""
    if isinstance(b, dict):
        assert isinstance(a, dict), f"{where}: {a!r} is not a message"
        for k, v in b.items():
            assert k in a, f"{where}: field {k} missing from the CDR message"
            same(a[k], v, f"{where}.{k}")
        return
    if isinstance(b, list):
        b = flat(b)
        assert isinstance(a, list) and len(a) == len(b), f"{where}: {a!r} against {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            same(x, y, f"{where}[{i}]")
        return
    if b is None:
        assert isinstance(a, float) and not math.isfinite(a), f"{where}: {a!r} against null"
        return
    if isinstance(b, float) or isinstance(a, float):
        assert float(a) == float(b), f"{where}: {a!r} against {b!r}"
        return
    assert a == b, f"{where}: {a!r} against {b!r}"


cdr, js = defaultdict(list), defaultdict(list)
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
        assert channel.message_encoding == "cdr", channel.message_encoding
        assert schema.encoding == "ros2msg", schema.encoding
        cdr[channel.topic].append(plain(decoded))
with open(sys.argv[2], "rb") as f:
    for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
        assert channel.message_encoding == "json", channel.message_encoding
        js[channel.topic].append(json.loads(message.data))

skip = tuple(x for x in (sys.argv[3] if len(sys.argv) > 3 else "").split(",") if x)
for d in (cdr, js):
    for topic in [t for t in d if skip and t.endswith(skip)]:
        del d[topic]
assert set(cdr) == set(js), f"channels differ: {sorted(set(cdr) ^ set(js))}"
for topic in sorted(cdr):
    a, b = cdr[topic], js[topic]
    assert len(a) == len(b), f"{topic}: {len(a)} CDR messages against {len(b)} JSON"
    for i, (x, y) in enumerate(zip(a, b)):
        same(x, y, f"{topic}#{i}")
    print(topic, len(a))
