"""The fleet recorder: every message of ``swarm/<fleet>/**`` and ``sim/<world>/**`` and every
liveliness change, decoded by the project's strict decoders and written to MCAP.

Zenoh callbacks only stamp the receive time and queue the raw payload; one writer thread
decodes, converts to JSON and writes, so a slow disk never stalls Zenoh's threads. A payload a
decoder refuses (or a key outside the contract) is written raw, base64, on the reject channel
``<namespace>/_rejects`` and counted; nothing a peer sends can stop the recorder.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.codec import DecodeError, Limits, RejectCounter, as_value, unpack_map
from swarm_agent.wire.messages import (
    Actuate,
    AgentState,
    Clock,
    Command,
    ControllerState,
    HierarchySnapshot,
    HostTick,
    LibraryEntry,
    Message,
    Role,
    Sensors,
    Snapshot,
    TrainEvent,
    TrainRequest,
)
from swarm_agent.wire.session import FifoInbox
from swarm_record.mcap_io import McapSink, RotatingSink, SizeLimitReached
from swarm_record.schemas import LIVELINESS_SCHEMA, REJECT_SCHEMA, SCHEMAS, to_json_value

__all__ = [
    "KIND_CLASSES",
    "REJECT_TOPIC",
    "RecordConfig",
    "Recorder",
    "all_schemas",
    "classify",
    "decode_payload",
]

log = logging.getLogger(__name__)

#: key kind (``keys.key_kind``) -> the message class whose decoder checks it
KIND_CLASSES: dict[str, type[Message]] = {
    "state": AgentState,
    "cmd": Command,
    "role": Role,
    "hierarchy": HierarchySnapshot,
    "host_tick": HostTick,
    "library": LibraryEntry,
    "controller_state": ControllerState,
    "train_op": TrainRequest,
    "train_event": TrainEvent,
    "sensors": Sensors,
    "actuate": Actuate,
    "clock": Clock,
    "snapshot": Snapshot,
}
REJECT_TOPIC = "_rejects"
"""Reject channel, under the recorded fleet's namespace: ``swarm/<fleet>/_rejects``."""
LIVELINESS = "liveliness"
REJECT = "reject"
SIM_INFO = "sim_info"
HOST_STATS = "host_stats"
_HOST_STATS_LIMITS = Limits(1 << 20, max_str=4096, max_array=4096, max_map=4096)
# kinds whose payload names the agent or robot of its key: a mismatch is a reject
_ID_KINDS = ("state", "role", "sensors", "actuate")
# kinds kept as "latest per key" and re-written at the start of every rotated part
_STICKY = ("hierarchy", "library", "role", SIM_INFO, "controller_state", HOST_STATS)


def all_schemas() -> dict[str, dict[str, Any]]:
    """Schema name -> JSON Schema of everything a recording may hold."""
    return {**SCHEMAS, LIVELINESS: LIVELINESS_SCHEMA, REJECT: REJECT_SCHEMA}


def classify(key: str) -> str:
    """The schema name of a concrete key: a message tag, ``sim_info``, or ``unknown``."""
    kind = keys.key_kind(key)
    if kind in KIND_CLASSES:
        return KIND_CLASSES[kind].TAG
    p = key.split("/")
    if len(p) == 3 and p[0] == "sim" and p[2] == "info":
        return SIM_INFO
    if len(p) == 4 and p[0] == "swarm" and p[2:] == ["host", "stats"]:
        return HOST_STATS
    return "unknown"


def decode_payload(key: str, data: bytes) -> tuple[str, dict[str, Any]]:
    """Check ``data`` (a payload received on ``key``) with the strict decoder of its kind.

    Returns ``(schema name, the payload's full map)``: every field, ``v``/``t`` and ``x_*``
    extensions included, as JSON-ready values. Raises DecodeError (reason ``unknown_key`` for
    a key outside the contract).
    """
    schema = classify(key)
    if schema == "unknown":
        raise DecodeError("", f"key {key!r} is not part of the wire contract", "unknown_key")
    if schema == SIM_INFO:
        from sim_bridge.net_hardware import SimInfoError, decode_info

        try:
            decode_info(data)
        except SimInfoError as exc:
            raise DecodeError("info", str(exc)) from None
    elif schema == HOST_STATS:  # a diagnostic map whose fields may grow (protocol.md §7)
        as_value(unpack_map(data, HOST_STATS, _HOST_STATS_LIMITS), HOST_STATS)
    else:
        cls = KIND_CLASSES[keys.key_kind(key)]
        msg = cls.from_wire(data)
        if keys.key_kind(key) in _ID_KINDS:
            want = key.split("/")[3]
            got = getattr(msg, "id")  # noqa: B009 (every _ID_KINDS message has an id)
            if got != want:
                raise DecodeError(f"{cls.TAG}.id", f"{got!r} disagrees with key", "mismatch")
    # the strict decode above already applied the type's size caps; this reads the raw map
    # (with extensions, which the dataclasses drop) for storage
    raw = msgpack.unpackb(data, raw=False, strict_map_key=True)
    try:
        return schema, to_json_value(raw)
    except ValueError as exc:
        raise DecodeError("", str(exc)) from None


@dataclass(frozen=True, slots=True, kw_only=True)
class RecordConfig:
    """What to record and where."""

    fleet: str  # the swarm/<fleet> namespace
    out: Path  # the -o file (or the base name of rotated parts)
    world: str | None = None  # the sim/<world> namespace (None: no world)
    max_bytes: int = 0  # size of one file (0: unlimited)
    rotate: bool = False  # at max_bytes start a new file instead of stopping
    keep: int = 0  # rotated files kept (0: all)
    flush_s: float = 1.0  # a chunk is closed at least this often: what a SIGKILL can lose
    queue: int = 1 << 17  # messages queued between Zenoh's threads and the writer (drop oldest)
    catch_up: bool = True  # query hierarchy, library, controller states and sim info at start
    stats_every: float = 5.0  # query the host's stats this often (a replay serves them; 0: off)
    # key kinds not to record (e.g. "sensors": most of a mining fleet's bytes are perception)
    skip: frozenset[str] = frozenset()


class Recorder:
    """Subscribes a session to a fleet (and world) and writes what arrives.

    Call :meth:`start`, then :meth:`poll` from the main loop (or let :meth:`run` do it), then
    :meth:`close`. ``stats`` has the counts the progress line shows.
    """

    def __init__(self, session: zenoh.Session, cfg: RecordConfig) -> None:
        self.session, self.cfg = session, cfg
        keys.validate_name(cfg.fleet)
        if cfg.world is not None:
            keys.validate_name(cfg.world, "world name")
        self.counter = RejectCounter()
        self.inbox: FifoInbox[tuple[int, int, str, str, bytes]] = FifoInbox(cfg.queue)
        self.stats: dict[str, int] = {"messages": 0, "rejects": 0, "liveliness": 0, "skipped": 0}
        unknown = set(cfg.skip) - set(KIND_CLASSES) - {SIM_INFO, HOST_STATS}
        if unknown:
            raise ValueError(f"cannot skip unknown key kind(s) {sorted(unknown)}")
        self._latest: dict[str, tuple[str, bytes]] = {}  # sticky key -> (schema, json)
        self._live: dict[str, bytes] = {}  # live token key -> its liveliness JSON
        self.t_start = time.monotonic()
        meta = {
            "fleet": cfg.fleet,
            "world": cfg.world or "",
            "protocol": "1",
            "started_ns": str(time.time_ns()),
        }
        self.sink = RotatingSink(
            cfg.out,
            schemas=all_schemas(),
            metadata=meta,
            max_bytes=cfg.max_bytes,
            rotate=cfg.rotate,
            keep=cfg.keep,
            on_new_file=self._carry_over,
        )
        self._subs: list[Any] = []
        self.full = False  # the size limit stopped the recording
        self.error = ""  # why writing failed (disk full, file removed...): recording stopped
        self._last_flush = time.monotonic()

    # -- zenoh side: stamp and queue only ----------------------------------------------------
    def _on_sample(self, sample: zenoh.Sample) -> None:
        t = time.time_ns()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        if self.cfg.skip and keys.key_kind(key) in self.cfg.skip:
            self.stats["skipped"] += 1  # (a lost increment under a race only blurs a count)
            return
        ts = sample.timestamp
        pub = t if ts is None else int(ts.get_time().timestamp() * 1e9)
        self.inbox.put((t, pub, "put", key, bytes(sample.payload.to_bytes())))

    def _on_reply(self, reply: zenoh.Reply) -> None:
        t = time.time_ns()
        if reply.ok is not None:
            data = bytes(reply.ok.payload.to_bytes())
            self.inbox.put((t, t, "put", str(reply.ok.key_expr), data))

    def query_stats(self) -> None:
        """Ask the host for its stats; the reply is recorded when it comes (never blocks)."""
        try:
            self.session.get(f"swarm/{self.cfg.fleet}/host/stats", self._on_reply, timeout=2.0)
        except zenoh.ZError as exc:
            log.warning("host stats query failed: %s", exc)

    def _on_token(self, sample: zenoh.Sample) -> None:
        t = time.time_ns()
        alive = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        self.inbox.put((t, t, alive, str(sample.key_expr), b""))

    def start(self) -> None:
        """Declare the subscribers, then fetch what a newcomer would query for."""
        f = self.cfg.fleet
        s = self.session
        self._subs.append(s.declare_subscriber(f"swarm/{f}/**", self._on_sample))
        self._subs.append(
            s.liveliness().declare_subscriber(f"swarm/{f}/alive/**", self._on_token, history=True)
        )
        if self.cfg.world is not None:
            self._subs.append(s.declare_subscriber(f"sim/{self.cfg.world}/**", self._on_sample))
        if self.cfg.catch_up:
            self.catch_up()

    def catch_up(self, timeout: float = 2.0) -> None:
        """Record the replies of the host's and the sim's queryables (state at start)."""
        selectors = [
            keys.hierarchy_key(self.cfg.fleet),
            keys.library_selector(self.cfg.fleet),
            keys.controller_state_selector(self.cfg.fleet),
        ]
        if self.cfg.world is not None:
            selectors.append(f"sim/{self.cfg.world}/info")
        for sel in selectors:
            try:
                for r in self.session.get(sel, timeout=timeout):
                    if r.ok is not None:
                        t = time.time_ns()
                        data = bytes(r.ok.payload.to_bytes())
                        self.inbox.put((t, t, "put", str(r.ok.key_expr), data))
            except zenoh.ZError as exc:
                log.warning("catch-up query %s failed: %s", sel, exc)

    # -- writer side -----------------------------------------------------------------------
    def _handle(self, item: tuple[int, int, str, str, bytes]) -> None:
        t, pub, what, key, data = item
        if what != "put":
            self._token(t, key, what == "alive")
            return
        try:
            schema, value = decode_payload(key, data)
        except DecodeError as exc:
            self._reject(t, key, data, exc.reason, str(exc))
            return
        body = json.dumps(value, separators=(",", ":"), allow_nan=False).encode()
        self.sink.write(key, schema, body, t, pub)
        self.stats["messages"] += 1
        if schema in _STICKY:
            self._latest[key] = (schema, body)

    def _token(self, t: int, key: str, alive: bool) -> None:
        try:
            _, atype, aid = keys.parse_alive_key(key)
        except keys.KeyFormatError as exc:
            self._reject(t, key, b"", "invalid", str(exc))
            return
        body = json.dumps({"alive": alive, "type": atype, "id": aid}).encode()
        self.sink.write(key, LIVELINESS, body, t, t)
        self.stats["liveliness"] += 1
        if alive:
            self._live[key] = body
        else:
            self._live.pop(key, None)

    def _reject(self, t: int, key: str, data: bytes, reason: str, error: str) -> None:
        import base64

        kind = keys.key_kind(key)
        self.counter.count(kind, reason, f"{key}: {error}")
        emit, more = self.counter.should_log(kind)
        if emit:
            log.warning("recorded a rejected %s payload (+%d): %s: %s", kind, more, key, error)
        body = {
            "key": key,
            "kind": kind,
            "reason": reason,
            "error": error[:4096],
            "payload_b64": base64.b64encode(data).decode("ascii"),
            "size": len(data),
        }
        self.sink.write(
            f"swarm/{self.cfg.fleet}/{REJECT_TOPIC}", REJECT, json.dumps(body).encode(), t, t
        )
        self.stats["rejects"] += 1

    def _carry_over(self, sink: McapSink) -> None:
        """A new part starts with the latest bulk state and live tokens (replayable alone)."""
        t = time.time_ns()
        for key, (schema, body) in self._latest.items():
            sink.write(key, schema, body, t, t)
        for key, body in self._live.items():
            sink.write(key, LIVELINESS, body, t, t)

    def poll(self, timeout: float = 0.05) -> bool:
        """Write what is queued (waiting up to ``timeout``); False once writing must stop (the
        size limit, or a write error: what reached the disk before it stays readable)."""
        if self.full or self.error:
            return False
        item = self.inbox.get(timeout)
        try:
            if item is not None:
                self._handle(item)
                for more in self.inbox.drain():
                    self._handle(more)
            now = time.monotonic()
            if now - self._last_flush >= self.cfg.flush_s:
                self._last_flush = now
                self.sink.flush()
            else:
                self.sink.check_size()
        except SizeLimitReached as exc:
            log.warning("%s: recording stops", exc)
            self.full = True
            return False
        except OSError as exc:
            self.error = f"cannot write {self.sink.sink.path}: {exc}"
            log.error("%s: recording stops", self.error)
            return False
        return True

    @property
    def dropped(self) -> int:
        """Messages lost because the writer fell behind by a whole queue."""
        return self.inbox.dropped

    def progress(self) -> str:
        """``messages 1234  3.2 MiB  640 msg/s  rejects 0`` for the progress line."""
        el = max(time.monotonic() - self.t_start, 1e-9)
        n = self.stats["messages"] + self.stats["liveliness"]
        return (
            f"{n} messages  {self.sink.size / 2**20:.2f} MiB  {n / el:.0f} msg/s  "
            f"rejects {self.stats['rejects']}  dropped {self.dropped}"
        )

    def run(
        self,
        stop: threading.Event,
        *,
        duration: float | None = None,
        progress: Callable[[str], None] | None = None,
        every: float = 1.0,
    ) -> None:
        """Write until ``stop`` is set, ``duration`` s passed or the size limit is reached."""
        last = next_stats = time.monotonic()
        while not stop.is_set():
            if not self.poll(0.05):
                break
            now = time.monotonic()
            if self.cfg.stats_every > 0 and now >= next_stats:
                next_stats = now + self.cfg.stats_every
                self.query_stats()
            if duration is not None and now - self.t_start >= duration:
                break
            if progress is not None and now - last >= every:
                last = now
                progress(self.progress())

    def close(self) -> dict[str, Any]:
        """Undeclare, write what is still queued, finish the file; returns the final counts."""
        for s in self._subs:
            try:
                s.undeclare()
            except zenoh.ZError:
                pass
        self._subs.clear()
        if not self.full and not self.error:
            try:
                for item in self.inbox.drain():
                    self._handle(item)
            except SizeLimitReached:
                self.full = True
            except OSError as exc:
                self.error = f"cannot write {self.sink.sink.path}: {exc}"
        try:
            self.sink.close()
        except OSError as exc:  # the summary did not fit: the chunks before it still read
            self.error = self.error or f"cannot finish {self.sink.sink.path}: {exc}"
        return {
            "error": self.error,
            **self.stats,
            "dropped": self.dropped,
            "bytes": self.sink.size,
            "files": [str(p) for p in self.sink.paths],
            "reject_kinds": self.counter.by_kind(),
            "size_limit_reached": self.full,
            "seconds": round(time.monotonic() - self.t_start, 3),
        }
