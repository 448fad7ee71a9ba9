"""Message types of the wire contract: frozen dataclasses with strict msgpack codecs.

Each class has ``TAG`` (the ``"t"`` value), ``LIMITS`` (decoder caps), ``to_wire() -> bytes``
and ``from_wire(payload) -> Self``. ``to_wire`` validates what it sends with the same checks a
receiver applies (raising :class:`EncodeError`), so a message that leaves a process is one its
peers accept. Sequence fields are tuples; free-form values (``doc``, ``args``, ``data``, the
hierarchy ``root``) are plain dicts and lists. Units are in docs/protocol.md.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, TypeVar

from swarm_agent.wire.codec import (
    DecodeError,
    Limits,
    Message,
    RejectCounter,
    as_bool,
    as_float,
    as_float_seq,
    as_int,
    as_list,
    as_map,
    as_opt_float,
    as_str,
    as_value,
    canonical_hash,
    check_fields,
)
from swarm_agent.wire.keys import CONTROLLER_ID_RE, ID_RE, TYPE_RE, key_kind

__all__ = [
    "ACTION_NAME_RE",
    "HOST_OPS",
    "MAX_COORD",
    "MAX_COUNT",
    "MAX_LIBRARY",
    "MAX_MEMBERS",
    "MAX_REAL",
    "MAX_SEQ",
    "MAX_TICK",
    "MAX_TS",
    "MAX_TTL",
    "MAX_VERSION",
    "MESSAGE_TYPES",
    "NO_ACTION",
    "STATUS_BASES",
    "TRAIN_OPS",
    "Action",
    "Actuate",
    "AgentState",
    "Clock",
    "Command",
    "ControllerState",
    "HierarchySnapshot",
    "HostRequest",
    "HostTick",
    "LibraryEntry",
    "Message",
    "Role",
    "Sensors",
    "Snapshot",
    "TrainEvent",
    "TrainReply",
    "TrainRequest",
    "decode_or_count",
]

log = logging.getLogger(__name__)

STATUS_BASES = ("ok", "idle", "safe", "training", "failed")
"""Agent status words; a status is ``<base>`` or ``<base>:<detail>`` (``safe:watchdog``)."""
_STATUS_RE = re.compile(r"(ok|idle|safe|training|failed)(:[A-Za-z0-9_.-]{1,64})?")
ACTION_NAME_RE = re.compile(r"[a-z][a-z0-9_]{0,31}")
"""An action name (``Actuate.action.kind``): a domain's action, as it declares it in
``Domain.actions``. The wire checks only this shape; which names a robot can carry out is its
domain's, checked where the actuation is interpreted (the driver, the simulator)."""
NO_ACTION = "none"
"""The action name every domain has (its action code 0): nothing besides moving."""
TRAIN_OPS = (
    "start", "switch", "keep", "undo", "fit", "save", "stop", "release", "take_over", "status",
)  # fmt: skip
HOST_OPS = ("behavior", "rollback", "set_behavior", "put_joint", "sessions")
"""Library and session operations on ``swarm/<fleet>/host/op`` (:class:`HostRequest`)."""
# controller / hierarchy node types may be capitalized ("Mining"), unlike agent types
_NODE_TYPE_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
_PATH_RE = re.compile(r"[A-Za-z0-9_@/.-]{0,256}")
_ISSUER_RE = re.compile(r"[A-Za-z0-9_@/:.-]{1,128}")
_SHA_RE = re.compile(r"[0-9a-f]{64}")

MAX_TICK = (1 << 48) - 1
"""Upper bound of every ``tick`` field (about 8,900 years at 1 kHz). Far below 2**63 so tick
arithmetic (``tick + period``, ``tick + 1``) stays inside int64 and exact in float64: a forged
``tick = 2**63 - 1`` is a counted reject, not an OverflowError in the receiver."""
MAX_SEQ = (1 << 53) - 1
"""Upper bound of every sequence number (``Command.seq``, ``AgentState.cmd_seq``,
``HostTick.seqs``, ``TrainEvent.seq``): exact in float64 (and JavaScript), far below 2**63 so
``seq + 1`` never overflows. The host's counter starts at its clock in microseconds (~2**51 in
2026), leaving two centuries before it reaches the bound."""

MAX_VERSION = (1 << 31) - 1
"""Upper bound of a library version (``LibraryEntry.version``, ``AgentState.version``)."""
MAX_COORD = 1e9
"""Largest magnitude of a world coordinate, offset, distance, velocity or angle (world units,
world units per tick, radians): far beyond any world, and small enough that squares and sums
stay finite and grid arithmetic stays inside int64."""
MAX_REAL = 1e15
"""Largest magnitude of a scenario reading (``Sensors.extra``), health or ore amount."""
MAX_TS = 1e11
"""Largest ``ts`` (seconds; unix time is ~1.8e9 in 2026, simulated time starts at 0)."""
MAX_TTL = 3600.0
"""Longest ``Command.ttl`` and ``Clock.dt`` (seconds): a forged command cannot keep a robot out
of safe mode for longer than this after the host goes silent."""
MAX_COUNT = 1 << 24
"""Largest count or group size in a hierarchy (agents per type, group min / pref / max)."""
MAX_MEMBERS = 1 << 14
"""Most agent ids in one hierarchy snapshot (all groups together): 16,384 robots."""
MAX_TEAM = 1 << 16
MAX_LIBRARY = 4096
"""Most behavior names in one library (``HierarchySnapshot.library``)."""

_MAX_STACK = 16
_MAX_FEATURES = 256
_MAX_FLAGS = 64
_MAX_BINDINGS = 16


# ---------------------------------------------------------------------------------------------
# field shapes shared by several messages


def _id(v: Any, p: str) -> str:
    return as_str(v, p, 64, pattern=ID_RE)


def _type(v: Any, p: str) -> str:
    return as_str(v, p, 32, pattern=TYPE_RE)


def _stack(v: Any, p: str) -> tuple[str, ...]:
    return as_list(v, p, _MAX_STACK, lambda x, q: as_str(x, q, 128, min_len=1))


def _features(v: Any, p: str) -> dict[str, float]:
    return as_map(v, p, _MAX_FEATURES, as_float, key_len=128)


def _flags(v: Any, p: str) -> dict[str, bool]:
    return as_map(v, p, _MAX_FLAGS, as_bool)


def _doc(v: Any, p: str, depth: int) -> dict[str, Any]:
    if not isinstance(v, Mapping):
        raise DecodeError(p, f"not a map ({type(v).__name__})")
    doc: dict[str, Any] = as_value(v, p, depth)
    return doc


def _tick(v: Any, p: str) -> int:
    return as_int(v, p, 0, MAX_TICK)


def _ts(v: Any, p: str) -> float:
    return as_float(v, p, 0.0, MAX_TS)


def _coord(v: Any, p: str) -> float:
    return as_float(v, p, -MAX_COORD, MAX_COORD)


def _pose(v: Any, p: str, n: int = 3) -> tuple[float, ...]:
    return as_list(v, p, n, _coord, min_len=n)


def _scalar(v: Any, p: str) -> Any:
    if type(v) is str:
        return as_str(v, p, 256)
    if type(v) is bool:
        return v
    if type(v) is int:
        return as_int(v, p, -(1 << 31), (1 << 31) - 1)
    return as_float(v, p)


# ---------------------------------------------------------------------------------------------
# fleet messages


@dataclass(frozen=True, slots=True)
class AgentState(Message):
    """Agent -> host, every tick: what controllers need to know about one agent."""

    TAG: ClassVar[str] = "state"
    LIMITS: ClassVar[Limits] = Limits(65536, max_str=256, max_array=64, max_map=256)

    id: str
    type: str
    tick: int  # agent tick counter, >= 0
    ts: float  # sender clock, seconds
    stack: tuple[str, ...] = ()  # running behavior stack, top level first, <= 16
    flags: dict[str, bool] = field(default_factory=dict)  # "done", "failed", "safe", ...
    features: dict[str, float] = field(default_factory=dict)  # feature name -> value, <= 256
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)  # x, y (world units), theta (rad)
    cmd_seq: int = -1  # seq of the last applied Command, -1 before the first
    status: str = "ok"  # "<base>[:<detail>]", base in STATUS_BASES ("training:<sid>")
    version: int = 0  # library version of the top-level behavior it runs (0: none / not one)
    commander: str = ""  # Command.issued_by of the last applied command ("" before the first)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        cmdr = m["commander"]
        return {
            "version": as_int(m["version"], f"{p}.version", 0, MAX_VERSION),
            "commander": ""
            if cmdr == ""
            else as_str(cmdr, f"{p}.commander", 128, pattern=_ISSUER_RE),
            "id": _id(m["id"], f"{p}.id"),
            "type": _type(m["type"], f"{p}.type"),
            "tick": _tick(m["tick"], f"{p}.tick"),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "stack": _stack(m["stack"], f"{p}.stack"),
            "flags": _flags(m["flags"], f"{p}.flags"),
            "features": _features(m["features"], f"{p}.features"),
            "pose": _pose(m["pose"], f"{p}.pose"),
            "cmd_seq": as_int(m["cmd_seq"], f"{p}.cmd_seq", -1, MAX_SEQ),
            "status": as_str(m["status"], f"{p}.status", 80, pattern=_STATUS_RE),
        }


def _target_ref(v: Any, p: str) -> dict[str, Any]:
    """A target reference: scalar fields, plus ``args`` (a map of scalars) for ground targets
    such as ``ClosestAgent(type=excavator)``; the engine validates the meaning."""

    def field(x: Any, q: str) -> Any:
        if q.endswith("['args']"):
            return as_map(x, q, 16, _scalar)
        return _scalar(x, q)

    return as_map(v, p, 32, field)


@dataclass(frozen=True, slots=True)
class Command(Message):
    """Controller (host) -> agent: run ``behavior`` with target bindings; latest ``seq`` wins."""

    TAG: ClassVar[str] = "cmd"
    LIMITS: ClassVar[Limits] = Limits(16384, max_str=256, max_array=16, max_map=32)

    seq: int  # >= 0, strictly increasing per issuer; an agent drops seq <= last applied
    behavior: str  # library behavior name
    bindings: dict[str, dict[str, Any]] = field(default_factory=dict)  # param -> target ref
    issued_by: str = "host"  # controller id (or "host", "trainer:<sid>")
    ts: float = 0.0  # sender clock, seconds
    ttl: float | None = None  # seconds without a fresh command before the agent goes safe
    # feature documents (HFA feature specs) the agent publishes while this command holds:
    # a trainer driving the agent over the network reads its draft's features from them
    report: tuple[dict[str, Any], ...] = ()

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        ttl = as_opt_float(m["ttl"], f"{p}.ttl", 0.0, MAX_TTL)
        if ttl == 0.0:
            raise DecodeError(f"{p}.ttl", f"must be in (0, {MAX_TTL:g}] s or null")

        def spec(d: Any, q: str) -> dict[str, Any]:
            if not isinstance(d, Mapping):
                raise DecodeError(q, "must be a map (a feature spec)")
            return dict(as_value(d, q, 6))

        return {
            "report": as_list(m["report"], f"{p}.report", 32, spec),
            "seq": as_int(m["seq"], f"{p}.seq", 0, MAX_SEQ),
            "behavior": as_str(m["behavior"], f"{p}.behavior", 64, pattern=ID_RE),
            "bindings": as_map(
                m["bindings"], f"{p}.bindings", _MAX_BINDINGS, _target_ref, key_pattern=ID_RE
            ),
            "issued_by": as_str(m["issued_by"], f"{p}.issued_by", 128, pattern=_ISSUER_RE),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "ttl": ttl,
        }


@dataclass(frozen=True, slots=True)
class Role(Message):
    """Host -> agent: its place in the hierarchy; ``controller == ""`` means unallocated."""

    TAG: ClassVar[str] = "role"
    LIMITS: ClassVar[Limits] = Limits(4096, max_str=256, max_array=4, max_map=16)

    id: str
    type: str
    hierarchy_version: int  # HierarchySnapshot.version this role belongs to
    path: str = ""  # controller path of the parent ("0/0/1"), "" if unallocated
    group: int = -1  # group index within the parent, -1 if unallocated
    index: int = -1  # position within that group, -1 if unallocated
    controller: str = ""  # parent controller id ("Mining@0/0/1"), "" if unallocated

    @property
    def allocated(self) -> bool:
        """Whether the agent has a place in the current hierarchy."""
        return self.controller != ""

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        ctrl = m["controller"]
        return {
            "id": _id(m["id"], f"{p}.id"),
            "type": _type(m["type"], f"{p}.type"),
            "hierarchy_version": as_int(
                m["hierarchy_version"], f"{p}.hierarchy_version", 0, MAX_SEQ
            ),
            "path": as_str(m["path"], f"{p}.path", 256, pattern=_PATH_RE),
            "group": as_int(m["group"], f"{p}.group", -1, 1 << 20),
            "index": as_int(m["index"], f"{p}.index", -1, 1 << 20),
            "controller": ""
            if ctrl == ""
            else as_str(ctrl, f"{p}.controller", 128, pattern=CONTROLLER_ID_RE),
        }


def _type_counts(v: Any, p: str) -> dict[str, int]:
    return as_map(
        v, p, 256, lambda x, q: as_int(x, q, 0, MAX_COUNT), key_len=32, key_pattern=TYPE_RE
    )


_NODE_FIELDS = ("type", "path", "groups")
_GROUP_FIELDS = ("index", "of", "kind", "min", "pref", "max", "members")
_MAX_NODE_DEPTH = 16


def _check_node(v: Any, p: str, depth: int, budget: list[int], seen: set[str]) -> dict[str, Any]:
    """One hierarchy NODE dict, recursively; ``budget`` caps the total number of nodes and
    ``seen`` collects the agent ids (at most MAX_MEMBERS, each placed once)."""
    if depth > _MAX_NODE_DEPTH:
        raise DecodeError(p, f"hierarchy deeper than {_MAX_NODE_DEPTH}")
    budget[0] -= 1
    if budget[0] < 0:
        raise DecodeError(p, "too many hierarchy nodes")
    if not isinstance(v, Mapping):
        raise DecodeError(p, f"node is not a map ({type(v).__name__})")
    check_fields(v, p, _NODE_FIELDS)
    groups = []
    gs = v["groups"]
    if not isinstance(gs, list | tuple) or len(gs) > 64:
        raise DecodeError(f"{p}.groups", "must be a list of at most 64 groups")
    for i, g in enumerate(gs):
        q = f"{p}.groups[{i}]"
        if not isinstance(g, Mapping):
            raise DecodeError(q, f"group is not a map ({type(g).__name__})")
        check_fields(g, q, _GROUP_FIELDS)
        kind = as_str(g["kind"], f"{q}.kind", 16, choices=("agent", "controller"))
        lo = as_int(g["min"], f"{q}.min", 0, MAX_COUNT)
        hi = None if g["max"] is None else as_int(g["max"], f"{q}.max", lo, MAX_COUNT)
        members: Any = g["members"]
        if not isinstance(members, list | tuple):
            raise DecodeError(f"{q}.members", "not a list")
        if kind == "agent":
            # the cap holds for the whole tree: a few huge member lists would cost every robot
            # memory and a slow view rebuild per snapshot (issue 16 item 16)
            if len(seen) + len(members) > MAX_MEMBERS:
                raise DecodeError(f"{q}.members", f"more than {MAX_MEMBERS} agents in the tree")
            out_ids = []
            for j, x in enumerate(members):
                aid = _id(x, f"{q}.members[{j}]")
                if aid in seen:
                    raise DecodeError(f"{q}.members[{j}]", f"agent {aid!r} is placed twice")
                seen.add(aid)
                out_ids.append(aid)
            members = out_ids
        else:
            if len(members) > 1 << 16:
                raise DecodeError(f"{q}.members", "more than 65536 controllers in one group")
            members = [
                _check_node(x, f"{q}.members[{j}]", depth + 1, budget, seen)
                for j, x in enumerate(members)
            ]
        groups.append(
            {
                "index": as_int(g["index"], f"{q}.index", 0, 1 << 20),
                "of": as_str(g["of"], f"{q}.of", 64, pattern=_NODE_TYPE_RE),
                "kind": kind,
                "min": lo,
                "pref": as_int(g["pref"], f"{q}.pref", 0, MAX_COUNT),
                "max": hi,
                "members": members,
            }
        )
    return {
        "type": as_str(v["type"], f"{p}.type", 64, pattern=_NODE_TYPE_RE),
        "path": as_str(v["path"], f"{p}.path", 256, pattern=_PATH_RE),
        "groups": groups,
    }


@dataclass(frozen=True, slots=True)
class HierarchySnapshot(Message):
    """Host: the scaled hierarchy (NODE tree) and which agents it uses."""

    TAG: ClassVar[str] = "hierarchy"
    LIMITS: ClassVar[Limits] = Limits(8 << 20, max_str=256, max_array=1 << 17, max_map=4096)

    version: int  # increases on every rescale
    root: dict[str, Any] | None  # NODE: {"type","path","groups":[{...,"members":[...]}]}
    # agents per type placed / left out (over max or no slot): the scaler's to_dict() counts,
    # so ``HierarchySnapshot(version, **scaled.to_dict())`` builds one
    allocated: dict[str, int] = field(default_factory=dict)
    unallocated: dict[str, int] = field(default_factory=dict)
    # the host's library as it is now: behavior name -> (newest version, its sha256). Robots
    # drop a version the host did not issue (docs/protocol.md, "Host-only messages")
    library: dict[str, tuple[int, str]] = field(default_factory=dict)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        root = m["root"]
        budget = [1 << 16]

        def issued(v: Any, q: str) -> tuple[int, str]:
            if not isinstance(v, list | tuple) or len(v) != 2:
                raise DecodeError(q, "must be [version, sha256]")
            return (
                as_int(v[0], f"{q}[0]", 1, MAX_VERSION),
                as_str(v[1], f"{q}[1]", 64, pattern=_SHA_RE),
            )

        return {
            "library": as_map(m["library"], f"{p}.library", MAX_LIBRARY, issued, key_pattern=ID_RE),
            "version": as_int(m["version"], f"{p}.version", 0, MAX_SEQ),
            "root": None if root is None else _check_node(root, f"{p}.root", 0, budget, set()),
            "allocated": _type_counts(m["allocated"], f"{p}.allocated"),
            "unallocated": _type_counts(m["unallocated"], f"{p}.unallocated"),
        }


@dataclass(frozen=True, slots=True)
class LibraryEntry(Message):
    """One behavior of the library, versioned and content-hashed (see :meth:`create`)."""

    TAG: ClassVar[str] = "library"
    LIMITS: ClassVar[Limits] = Limits(
        16 << 20,
        max_str=1 << 20,
        max_bin=16 << 20,
        max_array=1 << 20,
        max_map=1 << 16,
        max_depth=32,
    )

    name: str
    version: int  # >= 1, increases on every save of this name
    kind: str  # "hfa" (per-agent behavior) or "joint" (controller joint behavior)
    doc: dict[str, Any]  # the behavior document (the engine validates its semantics)
    sha256: str  # hex sha256 of canonical_packb(doc)

    @classmethod
    def create(cls, name: str, version: int, kind: str, doc: Mapping[str, Any]) -> LibraryEntry:
        """Build an entry with its hash computed (``doc`` normalized to plain dicts/lists)."""
        plain = as_value(dict(doc), "library.doc", cls.LIMITS.max_depth)
        return cls(name, version, kind, plain, canonical_hash(plain))

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        doc = _doc(m["doc"], f"{p}.doc", cls.LIMITS.max_depth)
        sha = as_str(m["sha256"], f"{p}.sha256", 64, pattern=_SHA_RE)
        if canonical_hash(doc) != sha:
            raise DecodeError(f"{p}.sha256", "does not match the hash of doc", "mismatch")
        return {
            "name": as_str(m["name"], f"{p}.name", 64, pattern=ID_RE),
            "version": as_int(m["version"], f"{p}.version", 1, MAX_VERSION),
            "kind": as_str(m["kind"], f"{p}.kind", 8, choices=("hfa", "joint")),
            "doc": doc,
            "sha256": sha,
        }


@dataclass(frozen=True, slots=True)
class ControllerState(Message):
    """Host: one virtual controller's state (its group features are its features)."""

    TAG: ClassVar[str] = "controller_state"
    LIMITS: ClassVar[Limits] = Limits(65536, max_str=256, max_array=64, max_map=256)

    id: str  # controller id ("Mining@0/0")
    type: str  # controller type ("Mining")
    tick: int
    ts: float = 0.0  # host clock, seconds
    stack: tuple[str, ...] = ()
    features: dict[str, float] = field(default_factory=dict)
    flags: dict[str, bool] = field(default_factory=dict)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "id": as_str(m["id"], f"{p}.id", 128, pattern=CONTROLLER_ID_RE),
            "type": as_str(m["type"], f"{p}.type", 64, pattern=_NODE_TYPE_RE),
            "tick": _tick(m["tick"], f"{p}.tick"),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "stack": _stack(m["stack"], f"{p}.stack"),
            "features": _features(m["features"], f"{p}.features"),
            "flags": _flags(m["flags"], f"{p}.flags"),
        }


# ---------------------------------------------------------------------------------------------
# simulated-world (or robot driver) messages


def _percept(v: Any, p: str) -> tuple[str, str, float, float, float]:
    if not isinstance(v, list | tuple) or len(v) != 5:
        raise DecodeError(p, "must be [type, id, dx, dy, dist]")
    return (
        as_str(v[0], f"{p}[0]", 32, pattern=TYPE_RE),
        as_str(v[1], f"{p}[1]", 64, pattern=ID_RE),
        _coord(v[2], f"{p}[2]"),
        _coord(v[3], f"{p}[3]"),
        as_float(v[4], f"{p}[4]", 0.0, MAX_COORD),
    )


@dataclass(frozen=True, slots=True)
class Sensors(Message):
    """Sim / driver -> agent, every tick: the robot's body and what it perceives."""

    TAG: ClassVar[str] = "sensors"
    LIMITS: ClassVar[Limits] = Limits(131072, max_str=128, max_array=512, max_map=64)

    id: str
    type: str
    tick: int  # world tick this reading belongs to
    pose: tuple[float, float, float]  # x, y (world units), theta (rad, CCW from +x)
    vel: tuple[float, float] = (0.0, 0.0)  # vx, vy in world units per tick
    health: float = 1.0
    max_health: float = 1.0  # >= 0
    disabled: bool = False
    perception: tuple[tuple[str, str, float, float, float], ...] = ()  # type,id,dx,dy,dist
    extra: dict[str, float] = field(default_factory=dict)  # scenario readings (e.g. "carrying")

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "id": _id(m["id"], f"{p}.id"),
            "type": _type(m["type"], f"{p}.type"),
            "tick": _tick(m["tick"], f"{p}.tick"),
            "pose": _pose(m["pose"], f"{p}.pose"),
            "vel": _pose(m["vel"], f"{p}.vel", 2),
            "health": as_float(m["health"], f"{p}.health", -MAX_REAL, MAX_REAL),
            "max_health": as_float(m["max_health"], f"{p}.max_health", 0.0, MAX_REAL),
            "disabled": as_bool(m["disabled"], f"{p}.disabled"),
            "perception": as_list(m["perception"], f"{p}.perception", 512, _percept),
            "extra": as_map(
                m["extra"], f"{p}.extra", 64, lambda x, q: as_float(x, q, -MAX_REAL, MAX_REAL)
            ),
        }


@dataclass(frozen=True, slots=True)
class Action:
    """The discrete part of an actuation: ``kind`` a domain's action name (``ACTION_NAME_RE``;
    ``"none"`` is nothing), ``target`` the agent / object it acts on, if it acts on one.

    Which names exist and which of them need a target is the domain's: the wire carries any
    well-formed name, with or without a target (except ``"none"``, which takes none), and the
    receiver that carries the action out refuses what its domain does not declare."""

    kind: str = NO_ACTION
    target: str | None = None  # agent / object id the action acts on

    def to_map(self) -> dict[str, Any]:
        """``{"kind": k}`` or ``{"kind": k, "target": id}``."""
        return (
            {"kind": self.kind}
            if self.target is None
            else {"kind": self.kind, "target": self.target}
        )

    @classmethod
    def from_map(cls, v: Any, p: str = "action") -> Action:
        """Validate an action map."""
        if not isinstance(v, Mapping):
            raise DecodeError(p, f"not a map ({type(v).__name__})")
        kind = as_str(v.get("kind"), f"{p}.kind", 32, pattern=ACTION_NAME_RE)
        targeted = kind != NO_ACTION and "target" in v
        check_fields(v, p, ("kind", "target") if targeted else ("kind",))
        return cls(kind, _id(v["target"], f"{p}.target") if targeted else None)


@dataclass(frozen=True, slots=True)
class Actuate(Message):
    """Agent -> sim / driver, every tick: desired velocity plus one discrete action."""

    TAG: ClassVar[str] = "actuate"
    LIMITS: ClassVar[Limits] = Limits(1024, max_str=64, max_array=4, max_map=8)

    id: str
    tick: int  # the Sensors.tick this actuation answers
    vel: tuple[float, float] = (0.0, 0.0)  # vx, vy in world units per tick (sim clamps speed)
    action: Action = Action()

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "id": _id(m["id"], f"{p}.id"),
            "tick": _tick(m["tick"], f"{p}.tick"),
            "vel": _pose(m["vel"], f"{p}.vel", 2),
            "action": Action.from_map(m["action"], f"{p}.action"),
        }


@dataclass(frozen=True, slots=True)
class Clock(Message):
    """Sim -> everyone: the world clock; in lockstep each tick waits for all actuations."""

    TAG: ClassVar[str] = "clock"
    LIMITS: ClassVar[Limits] = Limits(256, max_str=16, max_array=1, max_map=8)

    tick: int
    ts: float  # simulated seconds = tick * dt
    mode: str = "realtime"  # "realtime" | "lockstep"
    dt: float = 0.1  # seconds per tick, > 0

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        dt = as_float(m["dt"], f"{p}.dt", 0.0, MAX_TTL)
        if dt == 0.0:
            raise DecodeError(f"{p}.dt", f"must be in (0, {MAX_TTL:g}] s")
        return {
            "tick": _tick(m["tick"], f"{p}.tick"),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "mode": as_str(m["mode"], f"{p}.mode", 16, choices=("realtime", "lockstep")),
            "dt": dt,
        }


@dataclass(frozen=True, slots=True)
class HostTick(Message):
    """Host -> agents (lockstep only): controllers have stepped for ``tick``.

    ``seqs`` maps each agent id to the newest command sequence number the host has sent it, so
    an agent knows which command it must have applied before it steps tick ``tick``.
    """

    TAG: ClassVar[str] = "host_tick"
    LIMITS: ClassVar[Limits] = Limits(512 * 1024, max_str=128, max_array=8, max_map=8192)

    tick: int
    ts: float
    seqs: dict[str, int] = field(default_factory=dict)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "tick": _tick(m["tick"], f"{p}.tick"),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "seqs": as_map(
                m["seqs"],
                f"{p}.seqs",
                8192,
                lambda v, q: as_int(v, q, 0, MAX_SEQ),
                key_pattern=ID_RE,
            ),
        }


def _deposit(v: Any, p: str) -> tuple[str, float, float, float]:
    if not isinstance(v, list | tuple) or len(v) != 4:
        raise DecodeError(p, "must be [id, x, y, amount]")
    return (
        _id(v[0], f"{p}[0]"),
        _coord(v[1], f"{p}[1]"),
        _coord(v[2], f"{p}[2]"),
        as_float(v[3], f"{p}[3]", 0.0, MAX_REAL),
    )


_MAX_BODIES = 1 << 16
_SNAPSHOT_COLUMNS = (
    ("x", -MAX_COORD, MAX_COORD),
    ("y", -MAX_COORD, MAX_COORD),
    ("theta", -MAX_COORD, MAX_COORD),
    ("health", -MAX_REAL, MAX_REAL),
    ("max_health", 0.0, MAX_REAL),
)


@dataclass(frozen=True, slots=True)
class Snapshot(Message):
    """Sim -> viewers: the whole world as parallel arrays (one entry per body).

    ``max_health`` is each body's full health, ``team`` the body's team (-1 for the adversary:
    archers), ``disabled`` whether it is knocked out; ``ore`` is the ore each team has mined so
    far and ``map_size`` the side of the square world, so a viewer draws the map from snapshots
    alone.
    """

    TAG: ClassVar[str] = "snapshot"
    LIMITS: ClassVar[Limits] = Limits(16 << 20, max_str=64, max_array=_MAX_BODIES, max_map=16)

    tick: int
    ts: float = 0.0  # simulated seconds
    ids: tuple[str, ...] = ()
    types: tuple[str, ...] = ()
    x: tuple[float, ...] = ()  # world units
    y: tuple[float, ...] = ()
    theta: tuple[float, ...] = ()  # radians
    health: tuple[float, ...] = ()
    deposits: tuple[tuple[str, float, float, float], ...] = ()  # id, x, y, amount left
    max_health: tuple[float, ...] = ()  # per body, >= 0
    team: tuple[int, ...] = ()  # per body: team index, -1 for archers (no team)
    disabled: tuple[bool, ...] = ()  # per body
    ore: tuple[float, ...] = ()  # ore mined per team (index = team), each >= 0
    map_size: float = 0.0  # world side in world units (0: unknown)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        out: dict[str, Any] = {
            "tick": _tick(m["tick"], f"{p}.tick"),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "ids": as_list(m["ids"], f"{p}.ids", _MAX_BODIES, _id),
            "types": as_list(m["types"], f"{p}.types", _MAX_BODIES, _type),
            "deposits": as_list(m["deposits"], f"{p}.deposits", _MAX_BODIES, _deposit),
            "team": as_list(
                m["team"], f"{p}.team", _MAX_BODIES, lambda v, q: as_int(v, q, -1, MAX_TEAM)
            ),
            "disabled": as_list(m["disabled"], f"{p}.disabled", _MAX_BODIES, as_bool),
            "ore": as_list(m["ore"], f"{p}.ore", 1024, lambda v, q: as_float(v, q, 0.0, MAX_REAL)),
            "map_size": as_float(m["map_size"], f"{p}.map_size", 0.0, MAX_COORD),
        }
        n = len(out["ids"])
        for name, lo, hi in _SNAPSHOT_COLUMNS:
            col = as_float_seq(m[name], f"{p}.{name}", _MAX_BODIES)
            if col and not (lo <= min(col) and max(col) <= hi):
                bad = next(i for i, x in enumerate(col) if not lo <= x <= hi)
                raise DecodeError(f"{p}.{name}[{bad}]", f"{col[bad]} out of range [{lo}, {hi}]")
            out[name] = col
        for name in ("types", "x", "y", "theta", "health", "max_health", "team", "disabled"):
            if len(out[name]) != n:
                raise DecodeError(f"{p}.{name}", f"{len(out[name])} items, expected {n} (ids)")
        return out


# ---------------------------------------------------------------------------------------------
# training


@dataclass(frozen=True, slots=True)
class TrainRequest(Message):
    """Trainer -> host (``get`` payload on ``train/<sid>/op``): one training operation."""

    TAG: ClassVar[str] = "train_req"
    LIMITS: ClassVar[Limits] = Limits(
        4 << 20, max_str=1 << 16, max_bin=4 << 20, max_array=1 << 16, max_map=1024, max_depth=16
    )

    sid: str  # training session id (also in the key)
    op: str  # one of TRAIN_OPS
    args: dict[str, Any] = field(default_factory=dict)  # op arguments (free-form)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "sid": as_str(m["sid"], f"{p}.sid", 64, pattern=ID_RE),
            "op": as_str(m["op"], f"{p}.op", 16, choices=TRAIN_OPS),
            "args": _doc(m["args"], f"{p}.args", cls.LIMITS.max_depth),
        }


@dataclass(frozen=True, slots=True)
class HostRequest(Message):
    """Trainer -> host (``get`` payload on ``host/op``): one library or session operation.

    The answer is a :class:`TrainReply` (``ok``, ``error``, ``data``)."""

    TAG: ClassVar[str] = "host_req"
    LIMITS: ClassVar[Limits] = Limits(
        1 << 20, max_str=1 << 16, max_bin=1 << 16, max_array=4096, max_map=1024, max_depth=16
    )

    op: str  # one of HOST_OPS
    args: dict[str, Any] = field(default_factory=dict)  # op arguments (checked by the host)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "op": as_str(m["op"], f"{p}.op", 16, choices=HOST_OPS),
            "args": _doc(m["args"], f"{p}.args", cls.LIMITS.max_depth),
        }


@dataclass(frozen=True, slots=True)
class TrainReply(Message):
    """Host -> trainer: the answer to one TrainRequest."""

    TAG: ClassVar[str] = "train_rep"
    LIMITS: ClassVar[Limits] = Limits(
        16 << 20,
        max_str=1 << 20,
        max_bin=16 << 20,
        max_array=1 << 20,
        max_map=1 << 16,
        max_depth=32,
    )

    ok: bool
    error: str = ""  # why the op failed ("" when ok)
    data: dict[str, Any] = field(default_factory=dict)  # op results (free-form)

    @classmethod
    def success(cls, data: Mapping[str, Any] | None = None) -> TrainReply:
        """An ok reply."""
        return cls(True, "", dict(data or {}))

    @classmethod
    def failure(cls, error: str) -> TrainReply:
        """A failed reply."""
        return cls(False, error[:4096], {})

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "ok": as_bool(m["ok"], f"{p}.ok"),
            "error": as_str(m["error"], f"{p}.error", 4096),
            "data": _doc(m["data"], f"{p}.data", cls.LIMITS.max_depth),
        }


@dataclass(frozen=True, slots=True)
class TrainEvent(Message):
    """Host -> trainer (``train/<sid>/event``): session progress (sample recorded, fitted...)."""

    TAG: ClassVar[str] = "train_event"
    LIMITS: ClassVar[Limits] = Limits(
        4 << 20, max_str=1 << 16, max_bin=4 << 20, max_array=1 << 16, max_map=1024, max_depth=16
    )

    sid: str
    seq: int  # per-session event counter, >= 0
    kind: str  # event name ("sample", "fitted", "saved", "stopped", ...)
    ts: float = 0.0  # sender clock, seconds
    data: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def _check(cls, m: Mapping[str, Any], p: str) -> dict[str, Any]:
        return {
            "sid": as_str(m["sid"], f"{p}.sid", 64, pattern=ID_RE),
            "seq": as_int(m["seq"], f"{p}.seq", 0, MAX_SEQ),
            "kind": as_str(m["kind"], f"{p}.kind", 64, pattern=ID_RE),
            "ts": _ts(m["ts"], f"{p}.ts"),
            "data": _doc(m["data"], f"{p}.data", cls.LIMITS.max_depth),
        }


MESSAGE_TYPES: tuple[type[Message], ...] = (
    AgentState, Command, Role, HierarchySnapshot, LibraryEntry, ControllerState,
    Sensors, Actuate, Clock, Snapshot, TrainRequest, TrainReply, TrainEvent, HostTick,
    HostRequest,
)  # fmt: skip


M = TypeVar("M", bound=Message)


def decode_or_count(
    cls: type[M],
    payload: Any,
    counter: RejectCounter,
    key: str,
    *,
    expect: Mapping[str, Any] | None = None,
    logger: logging.Logger | None = None,
) -> M | None:
    """Decode ``payload`` as ``cls``; on failure count it, log (rate-limited) and return None.

    ``expect`` maps field names to the values the key implies (e.g. ``{"id": agent_id}``); a
    payload that disagrees is rejected with reason ``mismatch``. Safe to call in a callback.
    """
    kind = key_kind(key)
    if kind == "unknown":
        kind = cls.TAG
    try:
        msg = cls.from_wire(payload)
        for name, want in (expect or {}).items():
            got = getattr(msg, name)
            if got != want:
                raise DecodeError(
                    f"{cls.TAG}.{name}", f"{got!r} disagrees with key ({want!r})", "mismatch"
                )
        return msg
    except DecodeError as exc:
        error = f"{key}: {exc}"
        counter.count(kind, exc.reason, error)
        emit, suppressed = counter.should_log(kind)
        if emit:
            more = f" (+{suppressed} suppressed)" if suppressed else ""
            (logger or log).warning("rejected %s payload%s: %s", kind, more, error)
        return None
