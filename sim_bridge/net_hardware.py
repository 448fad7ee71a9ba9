"""The agent-side hardware for ``swarm agent --hardware sim:<world>``, and the sim's wire codec.

The simulator (``swarm sim serve``) exposes each mining robot exactly as a robot driver would:
``Sensors`` on ``sim/<world>/robot/<id>/sensors`` every tick, ``Actuate`` back on
``.../actuate``, and a queryable ``sim/<world>/info`` naming the robots. :class:`SimNetHardware`
is the :class:`~swarm_agent.hardware.Hardware` that turns those messages into the same
:class:`~swarm_agent.hardware.SensorFrame` the batch runner builds from the world (bit for bit:
floats travel as float64), which is what makes a lockstep distributed run equal a batch run.

Encoding choices inside the wire contract (docs/protocol.md, docs/drivers.md):

* percept ids and action targets are decimal world ids (``"417"``);
* ``Sensors.extra`` carries ``team`` and the domain's per-robot columns (``Domain.columns``;
  mining's: ``attached`` (world id or -1), ``mining`` (0/1), ``ore``), and nothing else: a
  reading the domain does not declare, or one not of its column's kind, is a counted reject;
* two extension fields (``x_`` fields are legal and ignored by readers that do not know them):
  ``Sensors.x_pflags`` (one PerceptFlag int per percept) and ``Actuate.x_face`` (desired heading
  in rad, or null: face along the velocity).

Callbacks only decode and enqueue; :meth:`SimNetHardware.read` (the agent's main loop) does the
rest, including re-sending the last actuation when the sim repeats a tick it is waiting on.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

import msgpack
import numpy as np
import zenoh

from swarm_agent.agent_link import PER_KEY_MAX
from swarm_agent.domains.mining_types import ObjType
from swarm_agent.hardware import ActuatorFrame, FrameColumn, SensorFrame
from swarm_agent.plugins import Domain, load_domain
from swarm_agent.wire import keys
from swarm_agent.wire.codec import (
    PROTOCOL_VERSION,
    DecodeError,
    Message,
    RejectCounter,
    as_float,
    as_int,
    as_list,
    as_opt_float,
    as_str,
    packb,
    unpack_map,
)
from swarm_agent.wire.messages import (
    ACTION_NAME_RE,
    MAX_COORD,
    MAX_TICK,
    NO_ACTION,
    Actuate,
    Sensors,
)
from swarm_agent.wire.session import QOS_LOCKSTEP, QOS_TELEMETRY, FifoInbox

__all__ = [
    "ACTION_CODES",
    "ACTION_NAMES",
    "INFO_LIMIT",
    "TARGETED_ACTIONS",
    "RobotInfo",
    "SimInfoError",
    "SimNetHardware",
    "count_reject",
    "decode_actuate",
    "decode_info",
    "decode_sensors",
    "encode_actuate",
    "fetch_info",
    "frame_from_sensors",
    "info_key",
    "select_robots",
]

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)

#: The mining world's actions by its action code (the mining domain's, in code order): what
#: ``swarm sim serve`` carries out and advertises in its info reply.
ACTION_NAMES = ("none", "attack", "shield", "attach", "mine", "detach")
#: wire action name -> the mining world's action code.
ACTION_CODES = {name: i for i, name in enumerate(ACTION_NAMES)}
#: The mining world's actions that act on a target (an agent or object id).
TARGETED_ACTIONS = frozenset({"attack", "shield", "attach"})
INFO_MAX_ACTIONS = 256
_TYPE_CODES = {t.name.lower(): int(t) for t in ObjType}
INFO_LIMIT = 4 << 20
INFO_MAX_ROBOTS = 1 << 16
"""Largest info reply accepted (bytes)."""


class SimInfoError(ValueError):
    """The simulator's info reply is missing, malformed, or lacks the requested robots."""


def info_key(world: str) -> str:
    """The sim's catalogue queryable: ``sim/<world>/info``."""
    return f"sim/{keys.validate_name(world, 'world name')}/info"


# ---------------------------------------------------------------------------------------------
# decoding with extension fields


def count_reject(
    counter: RejectCounter, key: str, exc: DecodeError, default_kind: str = "unknown"
) -> None:
    """Count and (rate-limited) log one reject, like ``decode_or_count`` does."""
    kind = keys.key_kind(key)
    if kind == "unknown":
        kind = default_kind
    error = f"{key}: {exc}"
    counter.count(kind, exc.reason, error)
    emit, suppressed = counter.should_log(kind)
    if emit:
        more = f" (+{suppressed} suppressed)" if suppressed else ""
        log.warning("rejected %s payload%s: %s", kind, more, error)


def _decode_ext(cls: type[M], payload: Any, expect_id: str | None) -> tuple[M, dict[str, Any]]:
    m = unpack_map(payload, cls.TAG, cls.LIMITS)
    msg = cls.from_map(m)
    if expect_id is not None and getattr(msg, "id", None) != expect_id:
        raise DecodeError(f"{cls.TAG}.id", f"{msg.id!r} disagrees with key", "mismatch")  # type: ignore[attr-defined]
    return msg, {k: v for k, v in m.items() if k.startswith("x_")}


TEAM_RANGE = (-1, 1 << 16)
"""``Sensors.extra["team"]``: the generic frame's ``team`` (an index, -1 for none), range checked
so a forged ``team = 1e300`` is a counted reject, not an OverflowError."""


def check_extra(extra: Mapping[str, float], columns: Sequence[FrameColumn] | None) -> None:
    """DecodeError unless ``extra`` holds only ``team`` and ``columns`` (None: any name), each
    value of its column's kind and range."""
    team = extra.get("team")
    lo, hi = TEAM_RANGE
    if team is not None and not (lo <= team <= hi and float(team).is_integer()):
        raise DecodeError("sensors.extra.team", f"{team!r} is not an integer in [{lo}, {hi}]")
    if columns is None:
        return
    by_name = {c.name: c for c in columns}
    for name, v in extra.items():
        if name == "team":
            continue
        col = by_name.get(name)
        if col is None:
            declared = ", ".join(by_name) or "none"
            raise DecodeError(f"sensors.extra.{name}", "not a column of the robots' domain "
                              f"(declared: {declared}; and team)")  # fmt: skip
        why = col.problem(v)
        if why is not None:
            raise DecodeError(f"sensors.extra.{name}", why)


def decode_sensors(
    payload: Any,
    counter: RejectCounter,
    key: str,
    expect_id: str | None = None,
    columns: Sequence[FrameColumn] | None = None,
) -> tuple[Sensors, np.ndarray] | None:
    """A Sensors message and its percept flags (zeros without ``x_pflags``); None if rejected.

    ``columns``: the domain's per-robot columns, the only ``extra`` readings accepted besides
    ``team`` (None: any reading; ``team`` is range checked either way).
    """
    try:
        msg, ext = _decode_ext(Sensors, payload, expect_id)
        raw = ext.get("x_pflags")
        if raw is None:
            flags = np.zeros(len(msg.perception), dtype=np.int64)
        else:
            vals = as_list(raw, "sensors.x_pflags", 512, lambda v, p: as_int(v, p, 0, 255))
            if len(vals) != len(msg.perception):
                raise DecodeError("sensors.x_pflags", "one flag per percept expected")
            flags = np.asarray(vals, dtype=np.int64)
        check_extra(msg.extra, columns)
        return msg, flags
    except DecodeError as exc:
        count_reject(counter, key, exc, "sensors")
        return None


def decode_actuate(
    payload: Any, counter: RejectCounter, key: str, expect_id: str | None = None
) -> tuple[Actuate, float] | None:
    """An Actuate message and its desired heading (NaN without ``x_face``); None if rejected."""
    try:
        msg, ext = _decode_ext(Actuate, payload, expect_id)
        face = as_opt_float(ext.get("x_face"), "actuate.x_face", -MAX_COORD, MAX_COORD)
        return msg, (math.nan if face is None else face)
    except DecodeError as exc:
        count_reject(counter, key, exc, "actuate")
        return None


def encode_actuate(
    rid: str,
    tick: int,
    vx: float,
    vy: float,
    code: int,
    target: int,
    face: float,
    actions: Sequence[str] = ACTION_NAMES,
) -> bytes:
    """One Actuate payload (valid by construction: non-finite values are sanitized).

    ``actions``: wire action name by ActuatorFrame code (the domain's ``actions``, each a wire
    action name); an unknown code is sent as ``none``. The target goes with the mining world's
    targeted actions (``TARGETED_ACTIONS``) only."""
    vx = vx if math.isfinite(vx) else 0.0
    vy = vy if math.isfinite(vy) else 0.0
    kind = actions[code] if 0 <= code < len(actions) else NO_ACTION
    action: dict[str, Any] = {"kind": kind}
    if kind in TARGETED_ACTIONS:
        if target < 0:
            action = {"kind": NO_ACTION}  # a targeted action without a target does nothing
        else:
            action["target"] = str(target)
    return packb(
        {
            "v": PROTOCOL_VERSION,
            "t": Actuate.TAG,
            "id": rid,
            "tick": tick,
            "vel": [vx, vy],
            "action": action,
            "x_face": face if math.isfinite(face) else None,
        }
    )


# ---------------------------------------------------------------------------------------------
# the info catalogue


class RobotInfo:
    """One robot the sim exposes: wire id, world id, type, team and per-robot attributes
    (``speed`` and whatever else the sim advertises, e.g. mining's ``attack_range``)."""

    __slots__ = ("attributes", "id", "team", "type", "wid")

    def __init__(self, d: Mapping[str, Any]) -> None:
        self.id = keys.validate_id(d.get("id"), "robot id")
        self.type = keys.validate_type(d.get("type"), "robot type")
        self.wid = as_int(d.get("wid"), "info.robots.wid", 0, 1 << 31)
        self.team = as_int(d.get("team"), "info.robots.team", -1, 1 << 16)
        attrs = {k: v for k, v in d.items() if k not in _INFO_FIXED}
        if len(attrs) > INFO_MAX_ATTRIBUTES:
            raise DecodeError("info.robots", f"more than {INFO_MAX_ATTRIBUTES} attributes")
        self.attributes: dict[str, float] = {
            "speed": as_float(d.get("speed"), "info.robots.speed", 0.0, MAX_COORD)
        }
        for k, v in attrs.items():
            if not (isinstance(k, str) and k.isidentifier() and len(k) <= 64):
                raise DecodeError("info.robots", f"attribute name {k!r} is not an identifier")
            self.attributes[k] = as_float(v, f"info.robots.{k}", 0.0, MAX_COORD)

    @property
    def speed(self) -> float:
        """Cruise speed, units per tick."""
        return self.attributes["speed"]


_INFO_FIXED = frozenset({"id", "type", "wid", "team", "speed"})
INFO_MAX_ATTRIBUTES = 16
"""Most per-robot attributes an info reply may advertise for one robot."""


def decode_info(payload: Any) -> dict[str, Any]:
    """Validate an info reply: ``{v, world, tick, map_size, robots: [RobotInfo...]}``, and
    ``actions`` (the action names the sim carries out) when the sim advertises them (else
    ``None``)."""
    data = payload.to_bytes() if hasattr(payload, "to_bytes") else bytes(payload)
    if len(data) > INFO_LIMIT:
        raise SimInfoError(f"info reply of {len(data)} bytes is too large")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, max_ext_len=0)
    except Exception as exc:
        raise SimInfoError(f"info reply is not msgpack ({exc})") from None
    if not isinstance(obj, dict) or obj.get("v") != PROTOCOL_VERSION:
        raise SimInfoError("info reply is not a version-1 map")
    robots = obj.get("robots")
    if not isinstance(robots, list):
        raise SimInfoError("info reply has no robots list")
    if len(robots) > INFO_MAX_ROBOTS:
        raise SimInfoError(f"info reply lists {len(robots)} robots, more than {INFO_MAX_ROBOTS}")
    try:
        return {
            "world": keys.validate_name(obj.get("world"), "world name"),
            "tick": as_int(obj.get("tick"), "info.tick", 0, MAX_TICK),
            "map_size": as_float(obj.get("map_size"), "info.map_size", 0.0, MAX_COORD),
            "robots": [RobotInfo(r) for r in robots if isinstance(r, dict)],
            "actions": None
            if obj.get("actions") is None
            else as_list(
                obj["actions"],
                "info.actions",
                INFO_MAX_ACTIONS,
                lambda v, p: as_str(v, p, 32, pattern=ACTION_NAME_RE),
            ),
        }
    except (DecodeError, keys.KeyFormatError) as exc:
        raise SimInfoError(f"bad info reply: {exc}") from None


def fetch_info(session: zenoh.Session, world: str, timeout: float) -> dict[str, Any]:
    """Query ``sim/<world>/info`` until it answers (retrying up to ``timeout`` seconds)."""
    deadline = time.monotonic() + timeout
    last = "no reply"
    while True:
        remaining = deadline - time.monotonic()
        try:
            for reply in session.get(info_key(world), timeout=max(0.2, min(1.0, remaining))):
                if reply.ok is not None:
                    return decode_info(reply.ok.payload)
        except SimInfoError as exc:
            last = str(exc)
        if time.monotonic() >= deadline:
            raise SimInfoError(f"sim {world!r} did not answer {info_key(world)} ({last})")
        time.sleep(0.1)


def select_robots(
    robots: Sequence[RobotInfo],
    *,
    ids: Sequence[str] = (),
    count: int = 0,
    prefix: str = "",
    skip: int = 0,
    agent_type: str | None = None,
) -> list[RobotInfo]:
    """The robots an agent process hosts: named ``ids``, or ``count`` of those matching."""
    by_id = {r.id: r for r in robots}
    if ids:
        missing = [i for i in ids if i not in by_id]
        if missing:
            raise SimInfoError(f"the sim has no robot(s) {missing} (it has {len(by_id)} robots)")
        return [by_id[i] for i in ids]
    pool = [
        r
        for r in robots
        if r.id.startswith(prefix) and (agent_type is None or r.type == agent_type)
    ][skip:]
    n = count if count > 0 else 1
    if len(pool) < n:
        raise SimInfoError(
            f"the sim has {len(pool)} robot(s) matching prefix {prefix!r} after skipping "
            f"{skip}; {n} requested"
        )
    return pool[:n]


# ---------------------------------------------------------------------------------------------
# the hardware


class SimNetHardware:
    """Hardware over the sim's network keys, for the robots one agent process hosts.

    Args:
        options: the agent's :class:`swarm_agent.drivers.DriverOptions` (its session, the world
            name after ``sim:``, which robots, lockstep or not, the reject counter).
    """

    clocked = True  # read() waits for the sim's ticks: the agent does not pace itself

    def __init__(self, options: Any) -> None:
        if options.session is None:
            raise ValueError("sim hardware needs the agent's zenoh session")
        self.session: zenoh.Session = options.session
        self.world = keys.validate_name(options.target, "world name")
        self.counter: RejectCounter = options.counter
        self.domain: Domain = options.domain or load_domain()
        self.columns = self.domain.columns
        self._type_codes = {name: i for i, name in enumerate(self.domain.percepts)}
        self.actions = self.domain.actions  # wire action names by code (checked by Domain)
        info = fetch_info(self.session, self.world, float(options.args.get("info_timeout", 30)))
        world_actions = info["actions"]
        stray = [a for a in self.actions if world_actions is not None and a not in world_actions]
        if stray:
            raise ValueError(f"domain {self.domain.name!r}: actions {stray} are not actions of "
                             f"sim world {self.world!r} (it carries out: "
                             f"{', '.join(world_actions)})")  # fmt: skip
        self.map_size = float(info["map_size"])
        self.catalogue: list[RobotInfo] = info["robots"]
        self.mine = select_robots(
            self.catalogue,
            ids=options.robot_ids,
            count=options.count,
            prefix=options.id_prefix,
            skip=options.skip,
            agent_type=options.agent_type,
        )
        self.n = len(self.mine)
        self.row_of = {r.id: i for i, r in enumerate(self.mine)}
        self.wids = np.array([r.wid for r in self.mine], dtype=np.int64)
        qos = QOS_LOCKSTEP if options.lockstep else QOS_TELEMETRY
        self._pubs = [qos.declare_publisher(self.session, keys.actuate_key(self.world, r.id))
                      for r in self.mine]  # fmt: skip
        self.inbox: FifoInbox[tuple[int, Sensors, np.ndarray]] = FifoInbox(maxlen=64 * self.n + 64)
        if self.n <= PER_KEY_MAX:
            self._subs = [
                self.session.declare_subscriber(
                    keys.sensors_key(self.world, r.id), self._callback(i, r.id)
                )
                for i, r in enumerate(self.mine)
            ]
        else:  # one thread per callback subscriber: many robots share a wildcard one
            self._subs = [
                self.session.declare_subscriber(keys.sensors_selector(self.world), self._any)
            ]
        self._pending: dict[int, dict[int, tuple[Sensors, np.ndarray]]] = {}
        self.last_tick = -1  # newest tick returned by read()
        self._last_payloads: list[bytes | None] = [None] * self.n
        self.written_tick = -1
        self.resent = 0

    def _callback(self, row: int, rid: str) -> Any:
        def cb(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            got = decode_sensors(
                sample.payload, self.counter, str(sample.key_expr), rid, self.columns
            )
            if got is not None:
                self.inbox.put((row, got[0], got[1]))

        return cb

    def _any(self, sample: zenoh.Sample) -> None:
        try:
            _, rid, _ = keys.parse_robot_key(str(sample.key_expr))
        except keys.KeyFormatError:
            return
        row = self.row_of.get(rid)
        if row is not None:  # other processes' robots: dropped before decoding
            self._callback(row, rid)(sample)

    # -- Hardware ---------------------------------------------------------------------------
    def robot_ids(self) -> list[int]:
        """World ids of the hosted robots, in row order."""
        return [int(w) for w in self.wids]

    def robots(self) -> list[RobotInfo]:
        """The hosted robots (agent id, type, world id, attributes)."""
        return list(self.mine)

    def attributes(self) -> dict[str, np.ndarray]:
        """Per-robot RobotContext attributes from the sim's catalogue: ``speed`` and the
        domain's attributes that the sim advertises for every hosted robot (others: the
        domain's defaults)."""
        names = ("speed", *(a for a in self.domain.attributes if a != "speed"))
        return {
            name: np.array([r.attributes[name] for r in self.mine], dtype=np.float64)
            for name in names
            if all(name in r.attributes for r in self.mine)
        }

    def world_size(self) -> tuple[float, float]:
        """(width, height) of the world."""
        return (self.map_size, self.map_size)

    def known_ids(self) -> dict[str, int]:
        """Agent id -> world id of every robot the sim exposes (for hierarchy targets)."""
        return {r.id: r.wid for r in self.catalogue}

    def _handle(self, item: tuple[int, Sensors, np.ndarray]) -> None:
        row, msg, flags = item
        t = msg.tick
        if t <= self.last_tick:
            # the sim repeats a tick it still waits on: our actuation may have been lost
            payload = self._last_payloads[row]
            if t == self.written_tick and payload is not None:
                self._pubs[row].put(payload)
                self.resent += 1
            return
        self._pending.setdefault(t, {})[row] = (msg, flags)
        if len(self._pending) > 64:  # a robot that never reports must not grow this forever
            del self._pending[min(self._pending)]

    def read(self, timeout: float) -> SensorFrame | None:
        """The newest tick for which every hosted robot's Sensors arrived (None on timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            for item in self.inbox.drain():
                self._handle(item)
            complete = [t for t, d in self._pending.items() if len(d) == self.n]
            if complete:
                t = max(complete)
                got = self._pending[t]
                self._pending = {k: v for k, v in self._pending.items() if k > t}
                self.last_tick = t
                rows = [got[i] for i in range(self.n)]
                return frame_from_sensors(t, self.wids, rows, self.columns, self._type_codes)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            nxt = self.inbox.get(timeout=min(remaining, 0.05))
            if nxt is not None:
                self._handle(nxt)

    def write(self, tick: int, act: ActuatorFrame) -> None:
        """Publish one Actuate per hosted robot for ``tick``."""
        vel = act.vel.tolist()
        face = act.face.tolist()
        code = act.action.tolist()
        target = act.target.tolist()
        for i, r in enumerate(self.mine):
            data = encode_actuate(
                r.id, tick, vel[i][0], vel[i][1], int(code[i]), int(target[i]), face[i],
                self.actions,
            )
            self._last_payloads[i] = data
            self._pubs[i].put(data)
        self.written_tick = tick

    def close(self) -> None:
        """Stop the robots (a last zero actuation) and undeclare subscribers."""
        if self.last_tick >= 0:
            try:
                self.write(self.last_tick, ActuatorFrame.zeros(self.n))
            except zenoh.ZError:
                pass
        for s in self._subs:
            s.undeclare()
        self._subs = []


def frame_from_sensors(
    tick: int,
    wids: np.ndarray,
    rows: Sequence[tuple[Sensors, np.ndarray]],
    columns: Sequence[FrameColumn] = (),
    type_codes: Mapping[str, int] | None = None,
) -> SensorFrame:
    """The SensorFrame of robots ``wids`` from their decoded Sensors (and percept flags).

    ``columns``: the domain's per-robot columns, read from each message's ``extra`` (a robot
    that does not report one gets its default; values were checked by :func:`decode_sensors`);
    ``type_codes``: type name -> code (the domain's percepts; default: mining's, the sim's).
    """
    codes = _TYPE_CODES if type_codes is None else type_codes
    n = len(rows)
    pose = np.array([m.pose for m, _ in rows], dtype=np.float64).reshape(n, 3)
    counts = [len(m.perception) for m, _ in rows]
    per = [p for m, _ in rows for p in m.perception]
    flags = [f for _, f in rows]
    ex = [m.extra for m, _ in rows]
    frame = SensorFrame(
        tick=tick,
        ids=np.asarray(wids, dtype=np.int64).copy(),
        type=np.array([codes.get(m.type, -1) for m, _ in rows], dtype=np.int64),
        team=np.array([int(e.get("team", -1)) for e in ex], dtype=np.int64),
        pos=pose[:, :2].copy(),
        heading=pose[:, 2].copy(),
        vel=np.array([m.vel for m, _ in rows], dtype=np.float64).reshape(n, 2),
        health=np.array([m.health for m, _ in rows], dtype=np.float64),
        max_health=np.array([m.max_health for m, _ in rows], dtype=np.float64),
        disabled=np.array([m.disabled for m, _ in rows], dtype=bool),
        extra={  # values checked by decode_sensors(columns): integral / 0-1 / in range
            c.name: np.array([e.get(c.name, c.default) for e in ex], dtype=c.dtype)
            for c in columns
        },
    )
    if per:
        frame.p_owner = np.repeat(np.arange(n, dtype=np.int64), counts)
        frame.p_type = np.array([codes.get(p[0], -1) for p in per], dtype=np.int64)
        frame.p_id = np.array([_int_id(p[1]) for p in per], dtype=np.int64)
        frame.p_rel = np.array([(p[2], p[3]) for p in per], dtype=np.float64).reshape(-1, 2)
        frame.p_dist = np.array([p[4] for p in per], dtype=np.float64)
        frame.p_flags = np.concatenate(flags).astype(np.int64)
    return frame


def _int_id(text: str) -> int:
    """A percept id as a world id (decimal); anything else is -1 (no world object)."""
    return int(text) if text.isdigit() and len(text) <= 12 else -1

