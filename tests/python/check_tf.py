"""Independent check of a cb log's robot model channels with the Python `mcap` package and the
standard library's XML parser: the log's `/robot_description` is a URDF; at several times, every
link of it chains through `/tf` to `world`; and the centre of mass computed from those link poses
and the URDF's inertials matches the simulator's own to 1 mm (`cb/<group>/sensor` `com`, same log_time).

Prints one line of figures; exits non-zero (an assertion) when a check fails.
usage: check_tf.py LOG.mcap [TIMES]"""
import json
import os
import sys
import xml.etree.ElementTree as ET

from mcap.reader import make_reader

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ros2_plain import plain  # noqa: E402




def messages(path):
    """(topic, schema name, log_time, message as a dict) of a CDR or JSON log."""
    factories = []
    try:
        from mcap_ros2.decoder import DecoderFactory

        factories.append(DecoderFactory())
    except ImportError:
        pass
    decoders = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                yield channel.topic, schema.name, message.log_time, json.loads(message.data)
                continue
            if channel.id not in decoders:
                decoders[channel.id] = next(
                    (d for d in (x.decoder_for(channel.message_encoding, schema) for x in factories) if d),
                    None,
                )
            decode = decoders[channel.id]
            assert decode is not None, f"no decoder for {channel.message_encoding} (pip install mcap-ros2-support)"
            yield channel.topic, schema.name, message.log_time, plain(decode(message.data))


path = sys.argv[1]
times = int(sys.argv[2]) if len(sys.argv) > 2 else 5

urdf = None
tfs = []  # (log_time, transforms)
coms = {}  # log_time -> com
for topic, schema, log_time, m in messages(path):
    if topic == "/robot_description":
        assert schema == "std_msgs/msg/String", schema
        urdf = m["data"]
    elif topic == "/tf":
        assert schema == "tf2_msgs/msg/TFMessage", schema
        tfs.append((log_time, m["transforms"]))
    elif topic.endswith("/sensor"):
        coms[log_time] = m["com"]
assert urdf is not None, "no /robot_description"
assert tfs, "no /tf"

robot = ET.fromstring(urdf)
links = {}
for link in robot.findall("link"):
    inertial = link.find("inertial")
    mass, c = 0.0, [0.0, 0.0, 0.0]
    if inertial is not None:
        mass = float(inertial.find("mass").get("value"))
        origin = inertial.find("origin")
        if origin is not None:
            c = [float(x) for x in origin.get("xyz", "0 0 0").split()]
    links[link.get("name")] = (mass, c)
assert links, "a URDF without links"


def rotate(q, v):
    """v rotated by the unit quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx = 2 * (y * v[2] - z * v[1])
    ty = 2 * (z * v[0] - x * v[2])
    tz = 2 * (x * v[1] - y * v[0])
    return [
        v[0] + w * tx + (y * tz - z * ty),
        v[1] + w * ty + (z * tx - x * tz),
        v[2] + w * tz + (x * ty - y * tx),
    ]


def multiply(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


picked = sorted({1 + round(i * (len(tfs) - 2) / max(times - 1, 1)) for i in range(times)})
worst_com, compared, hops_max = 0.0, 0, 0
for i in picked:
    t, transforms = tfs[i]
    parent = {}
    for tr in transforms:
        child = tr["child_frame_id"]
        assert child not in parent, f"{child} has two parents at {t}"
        p, r = tr["transform"]["translation"], tr["transform"]["rotation"]
        parent[child] = (
            tr["header"]["frame_id"],
            [p["x"], p["y"], p["z"]],
            (r["x"], r["y"], r["z"], r["w"]),
        )
    poses = {}
    for link in links:
        # Follow the chain up to world, composing: pose = T(world<-...<-link).
        pos, rot, at, hops = [0.0, 0.0, 0.0], (0.0, 0.0, 0.0, 1.0), link, 0
        while at != "world":
            assert at in parent, f"link {link}: frame {at} has no transform at {t}"
            up, p, q = parent[at]
            pos = [a + b for a, b in zip(rotate(q, pos), p)]
            rot = multiply(q, rot)
            at, hops = up, hops + 1
            assert hops <= len(links) + 1, f"a cycle above {link}"
        hops_max = max(hops_max, hops)
        poses[link] = (pos, rot)
    # The sim's first state of a world (tick 0, and the first after a reset) reports a centre
    # of mass of 0: rapier computes the bodies' mass properties at the first step.
    if t in coms and any(coms[t]):
        m_all = sum(m for m, _ in links.values())
        com = [0.0, 0.0, 0.0]
        for link, (m, c) in links.items():
            pos, rot = poses[link]
            w = [a + b for a, b in zip(rotate(rot, c), pos)]
            com = [a + m * b for a, b in zip(com, w)]
        com = [x / m_all for x in com]
        err = max(abs(a - b) for a, b in zip(com, coms[t]))
        worst_com = max(worst_com, err)
        compared += 1

assert compared > 0, "no sensor sample at the log_time of a picked /tf message"
print(
    f"tf: {len(tfs)} messages; {len(links)} links chained to world at {len(picked)} times "
    f"(at most {hops_max} hops); centre of mass from the transforms against the sim's at "
    f"{compared} times: max error {worst_com * 1000:.3f} mm"
)
assert worst_com < 0.001, f"the transforms put the centre of mass {worst_com} m from the sim's"
