"""Replay a recording: republish its messages with their original timing (or faster), onto
another fleet (and world) name.

Keys are renamed ``swarm/<recorded>/...`` -> ``swarm/<fleet>/...`` and ``sim/<recorded>/...``
-> ``sim/<world>/...``; payloads are re-encoded from their stored JSON with the same msgpack
framing every sender uses. Liveliness tokens are declared and undeclared as they were, and the
latest hierarchy, library entries, controller states and sim info are served by queryables, so
a console or a host catching up sees the replay as it would a live fleet. Rejected payloads
stay in the file and are not republished.
"""

from __future__ import annotations

import json
import logging
import statistics
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.codec import packb
from swarm_agent.wire.session import (
    QOS_BULK,
    QOS_COMMAND,
    QOS_LOCKSTEP,
    QOS_TELEMETRY,
    QoS,
)
from swarm_record.mcap_io import RecordedMessage, RecordingFile
from swarm_record.recorder import HOST_STATS, LIVELINESS, REJECT, SIM_INFO
from swarm_record.schemas import from_json_value

__all__ = ["ReplayConfig", "ReplayError", "Replayer", "merge_parts", "rename_key"]

log = logging.getLogger(__name__)

_QOS: dict[str, QoS] = {
    "cmd": QOS_COMMAND,
    "role": QOS_COMMAND,
    "train_req": QOS_COMMAND,
    "state": QOS_TELEMETRY,
    "controller_state": QOS_TELEMETRY,
    "sensors": QOS_TELEMETRY,
    "actuate": QOS_TELEMETRY,
    "snapshot": QOS_TELEMETRY,
    "hierarchy": QOS_BULK,
    "library": QOS_BULK,
    "train_event": QOS_BULK,
    "clock": QOS_LOCKSTEP,
    "host_tick": QOS_LOCKSTEP,
}
# served by queryables (latest value per key) as well as published
_QUERYABLE = ("hierarchy", "library", "controller_state", SIM_INFO, HOST_STATS)


class ReplayError(ValueError):
    """A replay that must not run (same fleet without --same-fleet, empty recording...)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ReplayConfig:
    """How to replay."""

    fleet: str  # fleet name to publish under
    world: str | None = None  # world name to publish under (None: the recorded one)
    rate: float = 1.0  # 2.0 = twice as fast
    same_fleet: bool = False  # explicitly allow publishing under the recorded fleet name


def merge_parts(files: Sequence[RecordingFile]) -> tuple[str, str, list[RecordedMessage]]:
    """The recorded fleet and world of ``files`` and all their messages by receive time."""
    fleets = {f.fleet for f in files}
    worlds = {f.world for f in files}
    if len(fleets) != 1 or len(worlds) != 1:
        raise ReplayError(f"the files record different fleets/worlds: {sorted(fleets | worlds)}")
    msgs = [m for f in files for m in f.messages]
    msgs.sort(key=lambda m: m.log_time)  # stable: same-time messages keep their file order
    return fleets.pop(), worlds.pop(), msgs


def rename_key(key: str, old_fleet: str, new_fleet: str, old_world: str, new_world: str) -> str:
    """``key`` moved from the recorded namespaces to the replay's (other keys unchanged)."""
    if key.startswith(f"swarm/{old_fleet}/"):
        return f"swarm/{new_fleet}/" + key[len(old_fleet) + 7 :]
    if old_world and key.startswith(f"sim/{old_world}/"):
        return f"sim/{new_world}/" + key[len(old_world) + 5 :]
    return key


class Replayer:
    """Republishes one recording on a session."""

    def __init__(
        self, session: zenoh.Session, files: Sequence[RecordingFile], cfg: ReplayConfig
    ) -> None:
        if not cfg.rate > 0:
            raise ReplayError(f"--rate must be > 0, got {cfg.rate}")
        self.session, self.cfg = session, cfg
        self.src_fleet, self.src_world, self.messages = merge_parts(files)
        keys.validate_name(cfg.fleet)
        if cfg.fleet == self.src_fleet and not cfg.same_fleet:
            raise ReplayError(
                f"the recording is of fleet {self.src_fleet!r}: replaying onto it would command "
                "that fleet if it is running. Give another --fleet, or --same-fleet to mean it."
            )
        self.world = cfg.world or self.src_world
        if self.world:
            keys.validate_name(self.world, "world name")
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._tokens: dict[str, Any] = {}
        self._latest: dict[str, bytes] = {}  # renamed queryable key -> payload
        self._lock = threading.Lock()
        self._queryables: list[Any] = []
        self.lateness_s: list[float] = []
        self.sent = 0
        self.skipped = 0

    def _rename(self, key: str) -> str:
        return rename_key(key, self.src_fleet, self.cfg.fleet, self.src_world, self.world)

    def _payload(self, m: RecordedMessage) -> bytes:
        value = from_json_value(json.loads(m.data))
        if m.schema == SIM_INFO and isinstance(value, dict) and "world" in value:
            value["world"] = self.world
        return packb(value)

    def _serve(self) -> None:
        """Answer the queued catch-up queries (from the replay loop, never a callback)."""
        for qa in self._queryables:
            while (query := qa.try_recv()) is not None:
                sel = zenoh.KeyExpr(str(query.key_expr))
                with self._lock:
                    hits = [
                        (k, v) for k, v in self._latest.items() if sel.intersects(zenoh.KeyExpr(k))
                    ]
                for k, v in hits:
                    query.reply(k, v)
                del query  # finalizes the reply

    def declare_queryables(self) -> None:
        """Answer catch-up queries on the renamed fleet and world with the latest values."""
        f = self.cfg.fleet
        sels = [
            keys.hierarchy_key(f),
            keys.library_selector(f),
            keys.controller_state_selector(f),
            f"swarm/{f}/host/stats",
        ]
        if self.world:
            sels.append(f"sim/{self.world}/info")
        for sel in sels:
            # a ring: a flood of queries drops the oldest instead of blocking zenoh's thread
            self._queryables.append(
                self.session.declare_queryable(sel, zenoh.handlers.RingChannel(64))
            )

    def _publish(self, m: RecordedMessage) -> None:
        key = self._rename(m.topic)
        if m.schema == REJECT:
            self.skipped += 1
            return
        if m.schema == LIVELINESS:
            alive = json.loads(m.data).get("alive") is True
            tok = self._tokens.pop(key, None)
            if tok is not None:
                tok.undeclare()
            if alive:
                self._tokens[key] = self.session.liveliness().declare_token(key)
            self.sent += 1
            return
        data = self._payload(m)
        if m.schema in _QUERYABLE:
            with self._lock:
                self._latest[key] = data
            if m.schema in (SIM_INFO, HOST_STATS):  # query replies: served, not published
                self.sent += 1
                return
        pub = self._pubs.get(key)
        if pub is None:
            qos = _QOS.get(m.schema, QOS_BULK)
            pub = self._pubs[key] = qos.declare_publisher(self.session, key)
        pub.put(data)
        self.sent += 1

    def run(self, stop: threading.Event) -> dict[str, Any]:
        """Publish every message at its (scaled) time; returns counts and the timing error."""
        self.declare_queryables()
        if not self.messages:
            return self.report(0.0)
        t0_rec = self.messages[0].log_time
        t0 = time.monotonic()
        for m in self.messages:
            due = t0 + (m.log_time - t0_rec) / 1e9 / self.cfg.rate
            while (delay := due - time.monotonic()) > 0 and not stop.is_set():
                self._serve()
                stop.wait(min(delay, 0.01))
            if stop.is_set():
                break
            self.lateness_s.append(time.monotonic() - due)
            try:
                self._publish(m)
            except (ValueError, zenoh.ZError) as exc:  # a stored value that cannot be sent
                self.skipped += 1
                log.warning("replay: skipped a message on %s: %s", m.topic, exc)
        return self.report(time.monotonic() - t0)

    def linger(self, stop: threading.Event, seconds: float) -> None:
        """Keep tokens and queryables up after the last message (a late console catches up)."""
        end = time.monotonic() + seconds
        while not stop.is_set() and time.monotonic() < end:
            self._serve()
            stop.wait(0.02)

    def report(self, elapsed: float) -> dict[str, Any]:
        """Counts and the timing error (how late each message went out, ms)."""
        late = sorted(x * 1e3 for x in self.lateness_s)

        def q(p: float) -> float:
            return round(late[min(len(late) - 1, int(p * len(late)))], 3) if late else 0.0

        return {
            "messages": self.sent,
            "skipped": self.skipped,
            "seconds": round(elapsed, 3),
            "fleet": self.cfg.fleet,
            "world": self.world,
            "timing_error_ms": {
                "median": round(statistics.median(late), 3) if late else 0.0,
                "p95": q(0.95),
                "p99": q(0.99),
                "max": round(late[-1], 3) if late else 0.0,
            },
        }

    def close(self) -> None:
        """Drop the tokens, publishers and queryables."""
        for tok in self._tokens.values():
            tok.undeclare()
        self._tokens.clear()
        for p in self._pubs.values():
            p.undeclare()
        self._pubs.clear()
        for q in self._queryables:
            q.undeclare()
        self._queryables.clear()
