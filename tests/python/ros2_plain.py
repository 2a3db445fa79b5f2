"""A decoded ROS 2 message (from `mcap-ros2-support`) as dicts, lists and numbers, for the
checks beside this file."""


def plain(obj):
    """`obj` with every message turned into a dict of its fields, recursively."""
    if isinstance(obj, (list, tuple)):
        return [plain(x) for x in obj]
    slots = getattr(obj, "__slots__", None)
    if slots:
        return {k: plain(getattr(obj, k)) for k in slots}
    return obj
