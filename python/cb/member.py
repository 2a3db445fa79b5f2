"""A member of a running CB group, over iceoryx2 shared memory.

What a Rust member gets from ``cb_runtime`` (``member``, ``ipc``, ``runner``), for Python:

* :class:`MemberEnv`: what the supervisor tells a member through its environment
  (``CB_GROUP``, ``CB_MEMBER``, ``CB_MODE``, ``CB_IOX_PREFIX``, ``CB_IOX_ROOT``, ``CB_OUT``,
  ``CB_SEED``, ``CB_RESTART``, ``CB_ERROR_FILE``; a member run by hand beside a running group
  finds the group's iceoryx2 domain through its state file, :func:`find_domain`).
* :class:`Group`: the member's iceoryx2 node in the group's own prefix, and typed
  :class:`Publisher` and :class:`Subscriber` ports on ``cb/<group>/<topic>``, opened with the
  service settings of the contract, so Rust and Python members share the same services.
  Samples are written and read in place in shared memory (a loan, one copy into or out of the
  ctypes value).
* :class:`Heartbeat`: the member's heartbeat on ``health`` every 20 ms, which the
  supervisor's watchdog, ``cb status`` and restarts read as they read a Rust member's.
* :func:`run`: the member's main: signals (SIGINT/SIGTERM end it cleanly, its supervisor's
  death too), the error it dies of written to ``CB_ERROR_FILE`` so ``cb launch`` names it.
"""

import ctypes
import os
import signal
import sys
import time

import iceoryx2 as iox2

from . import contract, seed
from .payloads import PAYLOADS, ContractError, encode_name

__all__ = ["MemberEnv", "Group", "Publisher", "Subscriber", "Heartbeat", "LoopStats", "run", "stopping"]

#: Heartbeat period, s (``cb_runtime::member::HEARTBEAT_INTERVAL_NS``).
HEARTBEAT_INTERVAL_S = 0.020

#: ``cb_shm_types::member_state``.
STARTING, RUNNING, SAFE, STOPPING = 0, 1, 2, 3

_stop = False


def stopping() -> bool:
    """Whether SIGINT or SIGTERM (or the supervisor's death) asked the member to stop."""
    return _stop


def _on_signal(_signum, _frame):
    global _stop
    _stop = True


def state_dir() -> str:
    """The private state directory (``cb_runtime::state_dir::state_dir``)."""
    d = os.environ.get("CB_STATE_DIR")
    if d:
        return d
    x = os.environ.get("XDG_RUNTIME_DIR")
    if x:
        return os.path.join(x, "cb")
    return "/tmp/cb-state-%d" % os.geteuid()


def find_domain(group: str):
    """The iceoryx2 domain (prefix, root) of the running ``group``, from its state file.

    The state directory must be this user's and not writable by others, and the file is read
    without following a link, as ``cb`` reads it; the domain's names are never rebuilt from
    the group's (they carry a random part per run)."""
    import json
    import stat

    if not group or len(group) > 32 or not all(c.isalnum() and c.isascii() or c in "_-" for c in group):
        raise ValueError("group name `%s` must be 1-32 characters of [A-Za-z0-9_-]" % group)
    d = state_dir()
    st = os.lstat(d)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o022:
        raise ContractError("state directory %s is not private to this user" % d)
    path = os.path.join(d, group + ".json")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError as e:
        raise ContractError("group `%s` is not running (no %s: %s)" % (group, path, e)) from None
    with os.fdopen(fd) as f:
        state = json.load(f)
    if not state.get("prefix") or not state.get("iox_root"):
        raise ContractError("%s names no iceoryx2 domain" % path)
    return state["prefix"], state["iox_root"]


class MemberEnv:
    """The member's view of its group (``cb_runtime::member::MemberEnv``)."""

    def __init__(self, default_member: str):
        env = lambda k: os.environ.get(k) or None  # noqa: E731
        self.group = env("CB_GROUP") or "default"
        self.member = env("CB_MEMBER") or default_member
        self.mode = env("CB_MODE") or "realtime"
        if self.mode not in ("realtime", "lockstep"):
            raise ValueError("CB_MODE: `%s` is neither `realtime` nor `lockstep`" % self.mode)
        self.prefix = env("CB_IOX_PREFIX")
        self.root = env("CB_IOX_ROOT")
        if not (self.prefix and self.root):
            self.prefix, self.root = find_domain(self.group)
        self.out = env("CB_OUT")
        self.restart = int(env("CB_RESTART") or 0)
        s = env("CB_SEED")
        try:
            self.seed = int(s) if s is not None else seed.DEFAULT_GROUP_SEED
        except ValueError:
            raise ValueError("CB_SEED: `%s` is not a whole number" % s) from None
        self.error_file = env("CB_ERROR_FILE")


def _service_name(group: str, topic: str) -> str:
    return "cb/%s/%s" % (group, topic)


class Publisher:
    """A never-blocking publisher that stamps each sample's header (tick, seq, stamp)."""

    def __init__(self, group: "Group", cls):
        self.cls = cls
        self._service = group._service(cls)
        self._port = (
            self._service.publisher_builder()
            .backpressure_strategy(iox2.BackpressureStrategy.DiscardData)
            .max_loaned_samples(2)
            .create()
        )
        self.seq = 0

    def publish(self, value, tick: int) -> int:
        """Publishes ``value`` for ``tick``; returns the stamp written (ns, CLOCK_MONOTONIC)."""
        self.seq += 1
        stamp = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        value.tick = tick
        value.seq = self.seq
        value.stamp_ns = stamp
        sample = self._port.loan_uninit()
        ctypes.memmove(sample.payload_ptr, ctypes.addressof(value), ctypes.sizeof(value))
        sample.assume_init().send()
        return stamp

    def update_connections(self):
        """Connects subscribers that came since the last send (and hands them the history)."""
        self._port.update_connections()

    def close(self):
        self._port.delete()


class Subscriber:
    """A subscriber that copies each sample out of shared memory and counts seq gaps."""

    def __init__(self, group: "Group", cls, buffer: int):
        self.cls = cls
        self._service = group._service(cls)
        self._port = (
            self._service.subscriber_builder()
            .buffer_size(max(1, min(buffer, cls.BUFFER)))
            .create()
        )
        self.last_seq = 0
        self.missed = 0

    def receive(self):
        """The oldest sample not yet taken, as a ctypes value, or None."""
        sample = self._port.receive()
        if sample is None:
            return None
        value = self.cls()
        ctypes.memmove(ctypes.addressof(value), sample.payload_ptr, ctypes.sizeof(value))
        sample.delete()
        if self.last_seq and value.seq > self.last_seq + 1:
            self.missed += value.seq - self.last_seq - 1
        # A restarted publisher counts from 1 again: follow it, as the Rust subscriber does.
        self.last_seq = value.seq
        return value

    def publishers(self) -> int:
        """Publishers connected to the service now."""
        return self._service.dynamic_config.number_of_publishers

    def close(self):
        self._port.delete()


class Group:
    """The member's iceoryx2 node in its group (``cb_runtime::ipc::GroupContext``)."""

    def __init__(self, env: MemberEnv):
        self.env = env
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(env.prefix)
        config.global_cfg.root_path = iox2.Path.new(env.root.rstrip("/") + "/")
        self.config = config
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(env.member))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .config(config)
            .create(iox2.ServiceType.Ipc)
        )
        self._services = {}

    def _service(self, cls):
        if cls.TOPIC in self._services:
            return self._services[cls.TOPIC]
        name = _service_name(self.env.group, cls.TOPIC)
        try:
            svc = (
                self.node.service_builder(iox2.ServiceName.new(name))
                .publish_subscribe(cls)
                .enable_safe_overflow(contract.SAFE_OVERFLOW)
                .subscriber_max_buffer_size(cls.BUFFER)
                .history_size(cls.HISTORY)
                .subscriber_max_borrowed_samples(contract.MAX_BORROWED)
                .max_publishers(contract.MAX_PUBLISHERS)
                .max_subscribers(contract.MAX_SUBSCRIBERS)
                .max_nodes(contract.MAX_NODES)
                .open_or_create()
            )
        except Exception as e:  # iceoryx2's own error types
            raise ContractError(
                "cannot open service `%s` (%s): %r; a service of another payload layout or "
                "settings refuses to open" % (name, cls.TYPE_NAME, e)
            ) from e
        self._services[cls.TOPIC] = svc
        return svc

    def publisher(self, name: str) -> Publisher:
        """A publisher of the payload ``name`` (``"PolicyCommand"``) on its topic."""
        return Publisher(self, PAYLOADS[name])

    def subscriber(self, name: str, buffer: int) -> Subscriber:
        """A subscriber of the payload ``name`` queuing up to ``buffer`` samples."""
        return Subscriber(self, PAYLOADS[name], buffer)


class Heartbeat:
    """The member's heartbeat on ``health``, at most every 20 ms (or when forced)."""

    def __init__(self, group: Group):
        self._pub = group.publisher("Heartbeat")
        self._beat = PAYLOADS["Heartbeat"]()
        self._beat.member = encode_name(group.env.member)
        self._beat.pid = os.getpid()
        self._next = 0.0

    def beat(self, state: int, progress: int, force: bool = False):
        now = time.monotonic()
        if force or now >= self._next:
            self._next = now + HEARTBEAT_INTERVAL_S
            self._beat.state = state
            self._beat.progress = progress
            self._pub.publish(self._beat, progress)


class LoopStats:
    """The member's loop statistics on ``loop_stats``, about once a second: cycles, and the
    samples its subscribers missed (the summary's and ``cb status``'s columns)."""

    INTERVAL_S = 1.0

    def __init__(self, group: Group):
        self._pub = group.publisher("LoopStats")
        self._stats = PAYLOADS["LoopStats"]()
        self._stats.member = encode_name(group.env.member)
        self._next = 0.0

    def publish(self, cycles: int, missed: int, tick: int, force: bool = False):
        now = time.monotonic()
        if force or now >= self._next:
            self._next = now + self.INTERVAL_S
            self._stats.cycles = cycles
            self._stats.missed_samples = missed
            self._pub.publish(self._stats, tick)


def _stop_with_parent():
    """SIGTERM when the supervisor dies (PR_SET_PDEATHSIG), as the Rust members do."""
    if not os.environ.get("CB_GROUP"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:
        _on_signal(signal.SIGTERM, None)


def run(main, default_member: str):
    """Runs ``main(env)`` as a member: signals installed, the error it raises written to
    ``CB_ERROR_FILE`` and printed, exit status 0 on a clean end and 1 on an error."""
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    _stop_with_parent()
    env = None
    try:
        env = MemberEnv(default_member)
        main(env)
    except Exception as e:  # the member's last word, for `cb launch`
        msg = "%s: %s" % (type(e).__name__, e)
        path = env.error_file if env else os.environ.get("CB_ERROR_FILE")
        if path:
            try:
                with open(path + ".tmp", "w") as f:
                    f.write(msg)
                os.replace(path + ".tmp", path)
            except OSError:
                pass
        print("error: " + msg, file=sys.stderr)
        sys.exit(1)
    sys.exit(0)
