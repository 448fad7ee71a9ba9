"""Zenoh session helpers: options from the CLI, a closing session context, QoS classes and
callback-safe inboxes.

Rules these helpers encode (docs/protocol.md, notes on zenoh-python 1.10):

- one session per process, always closed (a callback subscriber's non-daemon thread otherwise
  hangs interpreter exit);
- callbacks never block and never call zenoh: decode there, then hand the message to a
  :class:`LatestSlot` (latest-wins streams) or a :class:`FifoInbox` (ordered events);
- a user's JSON5 config file passes through untouched; only the options given explicitly
  (``--mode``, ``--connect``, ``--listen``, ``--multicast-scouting``) override it.
"""

from __future__ import annotations

import collections
import json
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh

from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.messages import Message, decode_or_count

__all__ = [
    "QOS_BULK",
    "QOS_COMMAND",
    "QOS_LOCKSTEP",
    "QOS_TELEMETRY",
    "FifoInbox",
    "LatestMap",
    "LatestSlot",
    "QoS",
    "ZenohOptions",
    "decoding_callback",
    "free_tcp_port",
    "install_signal_handlers",
    "open_session",
]

T = TypeVar("T")
MODES = ("peer", "client", "router")


@dataclass(frozen=True, slots=True)
class ZenohOptions:
    """How to open a session; ``None`` / empty fields leave the config file's value alone."""

    mode: str | None = None  # "peer" | "client" | "router"; None: config file's, else peer
    connect: tuple[str, ...] = ()  # endpoints to connect to, e.g. "tcp/127.0.0.1:7447"
    listen: tuple[str, ...] = ()  # endpoints to listen on
    config_file: str | None = None  # zenoh JSON5 config, loaded with Config.from_file
    scouting_multicast: bool | None = None  # None: off unless the config file turns it on
    shared_memory: bool | None = None  # None: off unless the config file turns it on
    overrides: tuple[tuple[str, str], ...] = ()  # extra (path, json5 value) inserts, last

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"zenoh mode {self.mode!r} is not one of {MODES}")
        for name in ("connect", "listen"):
            if isinstance(getattr(self, name), str):
                raise ValueError(f"ZenohOptions.{name} must be a tuple of endpoints, not a str")

    def to_config(self) -> zenoh.Config:
        """Build the ``zenoh.Config``: the file (or defaults), then the explicit overrides."""
        conf = zenoh.Config.from_file(self.config_file) if self.config_file else zenoh.Config()
        if self.mode is not None:
            conf.insert_json5("mode", json.dumps(self.mode))
        elif not self.config_file:
            conf.insert_json5("mode", '"peer"')
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        multicast = self.scouting_multicast
        if multicast is None and not self.config_file:
            multicast = False  # never discover strangers on the LAN by default
        if multicast is not None:
            conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
        shm = self.shared_memory
        if shm is None and not self.config_file:
            # Zenoh's default maps a 16 MiB segment into any process that meets a local SHM peer;
            # our payloads are small (state, commands, one robot's sensors), so it only costs RSS.
            shm = False
        if shm is not None:
            conf.insert_json5("transport/shared_memory/enabled", json.dumps(shm))
        for path, value in self.overrides:
            conf.insert_json5(path, value)
        return conf


@contextmanager
def open_session(opts: ZenohOptions | zenoh.Config) -> Iterator[zenoh.Session]:
    """Open a session and always close it on exit (also on exceptions)."""
    conf = opts.to_config() if isinstance(opts, ZenohOptions) else opts
    session = zenoh.open(conf)
    try:
        yield session
    finally:
        session.close()


def install_signal_handlers(
    stop: threading.Event, signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)
) -> Callable[[], None]:
    """Make SIGINT/SIGTERM set ``stop`` (main thread only); returns a function restoring them."""
    previous = {s: signal.getsignal(s) for s in signals}

    def _handler(signum: int, frame: Any) -> None:
        stop.set()

    for s in signals:
        signal.signal(s, _handler)

    def restore() -> None:
        for s, h in previous.items():
            signal.signal(s, h)

    return restore


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 free right now (bind to port 0 and release it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ---------------------------------------------------------------------------------------------
# QoS classes


@dataclass(frozen=True, slots=True)
class QoS:
    """Publication QoS of one key class (see the QoS table in docs/protocol.md)."""

    reliability: zenoh.Reliability
    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool

    def declare_publisher(self, session: zenoh.Session, key: str) -> zenoh.Publisher:
        """A long-lived publisher on ``key`` with this QoS."""
        return session.declare_publisher(
            key,
            reliability=self.reliability,
            congestion_control=self.congestion_control,
            priority=self.priority,
            express=self.express,
        )

    def put_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for a one-off ``session.put`` with this QoS."""
        return {
            "congestion_control": self.congestion_control,
            "priority": self.priority,
            "express": self.express,
        }


QOS_COMMAND = QoS(
    zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH, True
)
"""Commands and roles: never dropped, sent at once, ahead of telemetry."""
QOS_TELEMETRY = QoS(
    zenoh.Reliability.BEST_EFFORT, zenoh.CongestionControl.DROP, zenoh.Priority.DATA, False
)
"""State, sensors, actuation, snapshots in realtime mode: latest wins, drop under congestion."""
QOS_BULK = QoS(
    zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA, False
)
"""Library, hierarchy, controller states, training events: reliable, also served by queryables."""
QOS_LOCKSTEP = QoS(
    zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_LOW, True
)
"""Clock, sensors and actuation in lockstep mode: a lost sample would stall or fork the run."""


# ---------------------------------------------------------------------------------------------
# callback-safe inboxes


class LatestSlot(Generic[T]):
    """A thread-safe single slot holding the newest value; ``put`` never blocks for long."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: T | None = None
        self._version = 0
        self._taken = 0
        self._stamp: float | None = None

    def put(self, value: T) -> None:
        """Replace the held value (call from a zenoh callback)."""
        with self._cond:
            self._value = value
            self._version += 1
            self._stamp = time.monotonic()
            self._cond.notify_all()

    def latest(self) -> T | None:
        """The newest value, fresh or not (None before the first put)."""
        with self._cond:
            return self._value

    def take(self) -> T | None:
        """The newest value if it arrived since the last take/wait, else None."""
        with self._cond:
            if self._version == self._taken:
                return None
            self._taken = self._version
            return self._value

    def wait(self, timeout: float | None = None) -> T | None:
        """Block until a value newer than the last take arrives; None on timeout."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._version != self._taken, timeout):
                return None
            self._taken = self._version
            return self._value

    @property
    def count(self) -> int:
        """How many values were put so far."""
        with self._cond:
            return self._version

    def age(self) -> float | None:
        """Seconds (monotonic) since the last put, None before the first (for watchdogs)."""
        with self._cond:
            return None if self._stamp is None else time.monotonic() - self._stamp


class LatestMap(Generic[T]):
    """Newest value per key (e.g. per agent id) plus the set of keys updated since a drain.

    Args:
        maxlen: most keys held (None: unbounded, for keys the owner checks before ``put``);
            past it the least recently updated key is evicted and counted in ``evicted``, so
            keys taken from the network (forged ids) cannot grow it without bound.
    """

    def __init__(self, maxlen: int | None = None) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, T] = {}
        self._dirty: set[str] = set()
        self._maxlen = maxlen
        self.evicted = 0

    def put(self, key: str, value: T) -> None:
        """Store ``value`` as the newest for ``key``."""
        with self._lock:
            if self._maxlen is not None:
                self._values.pop(key, None)  # re-inserted last: dict order is update order
                if len(self._values) >= self._maxlen:
                    old = next(iter(self._values))
                    del self._values[old]
                    self._dirty.discard(old)
                    self.evicted += 1
            self._values[key] = value
            self._dirty.add(key)

    def get(self, key: str) -> T | None:
        """The newest value of ``key`` or None."""
        with self._lock:
            return self._values.get(key)

    def pop(self, key: str) -> T | None:
        """Forget ``key`` (an agent left); returns its last value."""
        with self._lock:
            self._dirty.discard(key)
            return self._values.pop(key, None)

    def __len__(self) -> int:
        with self._lock:
            return len(self._values)

    def snapshot(self) -> dict[str, T]:
        """A copy of every key's newest value."""
        with self._lock:
            return dict(self._values)

    def drain_updated(self) -> dict[str, T]:
        """Newest values of the keys updated since the previous drain."""
        with self._lock:
            out = {k: self._values[k] for k in self._dirty}
            self._dirty.clear()
            return out


class FifoInbox(Generic[T]):
    """A bounded FIFO; when full the oldest item is dropped and counted (callbacks never block)."""

    def __init__(self, maxlen: int = 1024) -> None:
        self._cond = threading.Condition()
        self._items: collections.deque[T] = collections.deque()
        self._maxlen = maxlen
        self.dropped = 0

    def put(self, item: T) -> None:
        """Append ``item``, dropping the oldest one if full."""
        with self._cond:
            if len(self._items) >= self._maxlen:
                self._items.popleft()
                self.dropped += 1
            self._items.append(item)
            self._cond.notify()

    def get(self, timeout: float | None = None) -> T | None:
        """Pop the oldest item, waiting up to ``timeout`` s; None on timeout."""
        with self._cond:
            if not self._cond.wait_for(lambda: bool(self._items), timeout):
                return None
            return self._items.popleft()

    def drain(self) -> list[T]:
        """Pop everything queued, oldest first, without waiting."""
        with self._cond:
            out = list(self._items)
            self._items.clear()
            return out

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


def decoding_callback(
    cls: type[Message],
    sink: Callable[[str, Any], None],
    counter: RejectCounter,
) -> Callable[[zenoh.Sample], None]:
    """A subscriber callback: decode each PUT sample as ``cls`` and call ``sink(key, msg)``.

    Rejects are counted in ``counter``; DELETE samples are ignored. ``sink`` must not block
    (``LatestMap.put``, ``FifoInbox.put`` via a lambda, ``LatestSlot.put``...).
    """

    def callback(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        msg = decode_or_count(cls, sample.payload, counter, key)
        if msg is not None:
            sink(key, msg)

    return callback
