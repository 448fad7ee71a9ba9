"""Zenoh key expressions of the wire contract: builders, selectors and parsers.

Fleet namespace ``swarm/<fleet>/...``, simulated-world namespace ``sim/<world>/...``; see
docs/protocol.md for who publishes and subscribes on each key. Every chunk taken from the
outside is validated, so a key built here never contains a wildcard (``*``), a separator
(``/``), a DSL character (``$``, ``?``, ``#``) or a verbatim marker (``@``).

Controller ids (the scaler's ``Mining@0/0/0``) contain ``@`` and ``/``; in a key they are
escaped ``@`` -> ``~`` and ``/`` -> ``.`` (``Mining~0.0.0``). Controller ids therefore may not
contain ``~`` or ``.`` themselves, which keeps the escaping a bijection.
"""

from __future__ import annotations

import re

from swarm_agent.wire.codec import WireError

__all__ = [
    "CONTROLLER_ID_RE",
    "HOST_QUERYABLES",
    "ID_RE",
    "TYPE_RE",
    "KeyFormatError",
    "actuate_key",
    "actuate_selector",
    "agent_cmd_key",
    "agent_key_selector",
    "agent_role_key",
    "agent_state_key",
    "alive_key",
    "alive_selector",
    "clock_key",
    "controller_state_key",
    "controller_state_selector",
    "escape_controller_id",
    "hierarchy_key",
    "host_key",
    "host_tick_key",
    "key_kind",
    "library_key",
    "library_selector",
    "parse_agent_key",
    "parse_alive_key",
    "parse_controller_state_key",
    "parse_library_key",
    "parse_robot_key",
    "parse_train_key",
    "robot_key_selector",
    "sensors_key",
    "sensors_selector",
    "snapshot_key",
    "train_event_key",
    "train_event_selector",
    "train_op_key",
    "train_op_selector",
    "unescape_controller_id",
    "validate_controller_id",
    "validate_id",
    "validate_name",
    "validate_type",
]

ID_RE = re.compile(r"[A-Za-z0-9_.-]{1,64}")
"""Agent ids, fleet and world names, behavior (library) names, training session ids."""
TYPE_RE = re.compile(r"[a-z][a-z0-9_]{0,31}")
"""Agent types (``archer``, ``miner``)."""
CONTROLLER_ID_RE = re.compile(r"[A-Za-z][A-Za-z0-9_@/-]{0,127}")
"""Controller ids as the scaler writes them (``Mining@0/0/0``): a letter first, no ``.``/``~``."""
_ESCAPED_CONTROLLER_RE = re.compile(r"[A-Za-z][A-Za-z0-9_~.-]{0,127}")

AGENT_KINDS = ("state", "cmd", "role")
ROBOT_KINDS = ("sensors", "actuate")


class KeyFormatError(WireError):
    """A key or key chunk does not fit the contract."""


def _check(value: object, pattern: re.Pattern[str], what: str) -> str:
    if not isinstance(value, str) or not pattern.fullmatch(value):
        raise KeyFormatError(f"{what} {value!r} must match {pattern.pattern}")
    # '.' and '..' alone are legal regex matches but confusing path-like chunks
    if value in (".", ".."):
        raise KeyFormatError(f"{what} {value!r} is not a valid chunk")
    return value


def validate_id(value: object, what: str = "agent id") -> str:
    """Return ``value`` if it is an id (``[A-Za-z0-9_.-]{1,64}``), else raise KeyFormatError."""
    return _check(value, ID_RE, what)


def validate_name(value: object, what: str = "fleet name") -> str:
    """Fleet / world / behavior names follow the id rule."""
    return _check(value, ID_RE, what)


def validate_type(value: object, what: str = "agent type") -> str:
    """Return ``value`` if it is an agent type (``[a-z][a-z0-9_]{0,31}``)."""
    return _check(value, TYPE_RE, what)


def validate_controller_id(value: object) -> str:
    """Return ``value`` if it is a controller id (a letter, then ``[A-Za-z0-9_@/-]``, <= 128)."""
    return _check(value, CONTROLLER_ID_RE, "controller id")


def escape_controller_id(cid: str) -> str:
    """``Mining@0/0/0`` -> ``Mining~0.0.0`` (one key chunk)."""
    return validate_controller_id(cid).replace("@", "~").replace("/", ".")


def unescape_controller_id(chunk: str) -> str:
    """Inverse of :func:`escape_controller_id`."""
    _check(chunk, _ESCAPED_CONTROLLER_RE, "escaped controller id")
    return validate_controller_id(chunk.replace("~", "@").replace(".", "/"))


def _split(key: object, n: int, head: tuple[str | None, ...], what: str) -> list[str]:
    """Split ``key`` into exactly ``n`` chunks whose fixed positions equal ``head`` entries."""
    if not isinstance(key, str):
        raise KeyFormatError(f"{what} key must be a string, got {type(key).__name__}")
    parts = key.split("/")
    if len(parts) != n or any(h is not None and p != h for p, h in zip(parts, head)):
        shape = "/".join(h if h is not None else "<...>" for h in head)
        raise KeyFormatError(f"{key!r} is not a {what} key ({shape})")
    return parts


# ---------------------------------------------------------------------------------------------
# fleet namespace: swarm/<fleet>/...


def _fleet(fleet: str) -> str:
    return f"swarm/{validate_name(fleet)}"


def alive_key(fleet: str, agent_type: str, agent_id: str) -> str:
    """Liveliness token of one agent: ``swarm/<fleet>/alive/<type>/<id>``."""
    return f"{_fleet(fleet)}/alive/{validate_type(agent_type)}/{validate_id(agent_id)}"


def alive_selector(fleet: str, agent_type: str | None = None) -> str:
    """Every agent's token (optionally of one type): liveliness subscriber / get selector."""
    t = "*" if agent_type is None else validate_type(agent_type)
    return f"{_fleet(fleet)}/alive/{t}/*"


def parse_alive_key(key: str) -> tuple[str, str, str]:
    """``swarm/<fleet>/alive/<type>/<id>`` -> ``(fleet, type, id)``."""
    p = _split(key, 5, ("swarm", None, "alive", None, None), "liveliness")
    return (
        validate_name(p[1]),
        validate_type(p[3]),
        validate_id(p[4]),
    )


def agent_state_key(fleet: str, agent_id: str) -> str:
    """Agent -> host: ``swarm/<fleet>/agent/<id>/state``."""
    return f"{_fleet(fleet)}/agent/{validate_id(agent_id)}/state"


def agent_cmd_key(fleet: str, agent_id: str) -> str:
    """Host (controller) -> agent: ``swarm/<fleet>/agent/<id>/cmd``."""
    return f"{_fleet(fleet)}/agent/{validate_id(agent_id)}/cmd"


def agent_role_key(fleet: str, agent_id: str) -> str:
    """Host -> agent: ``swarm/<fleet>/agent/<id>/role``."""
    return f"{_fleet(fleet)}/agent/{validate_id(agent_id)}/role"


def agent_key_selector(fleet: str, kind: str) -> str:
    """Every agent's ``state``, ``cmd`` or ``role`` key: ``swarm/<fleet>/agent/*/<kind>``."""
    if kind not in AGENT_KINDS:
        raise KeyFormatError(f"agent key kind {kind!r} is not one of {AGENT_KINDS}")
    return f"{_fleet(fleet)}/agent/*/{kind}"


def parse_agent_key(key: str) -> tuple[str, str, str]:
    """``swarm/<fleet>/agent/<id>/<kind>`` -> ``(fleet, id, kind)``."""
    p = _split(key, 5, ("swarm", None, "agent", None, None), "agent")
    if p[4] not in AGENT_KINDS:
        raise KeyFormatError(f"{key!r}: agent key kind {p[4]!r} is not one of {AGENT_KINDS}")
    return validate_name(p[1]), validate_id(p[3]), p[4]


def hierarchy_key(fleet: str) -> str:
    """Host: the scaled hierarchy (publication and queryable): ``swarm/<fleet>/hierarchy``."""
    return f"{_fleet(fleet)}/hierarchy"


def host_tick_key(fleet: str) -> str:
    """Host lockstep marker (controllers stepped for a tick): ``swarm/<fleet>/tick``."""
    return f"{_fleet(fleet)}/tick"


def library_key(fleet: str, name: str) -> str:
    """One behavior of the library: ``swarm/<fleet>/library/<name>``."""
    return f"{_fleet(fleet)}/library/{validate_name(name, 'behavior name')}"


def library_selector(fleet: str) -> str:
    """The whole library (subscriber, queryable, get): ``swarm/<fleet>/library/**``."""
    return f"{_fleet(fleet)}/library/**"


def parse_library_key(key: str) -> tuple[str, str]:
    """``swarm/<fleet>/library/<name>`` -> ``(fleet, name)``."""
    p = _split(key, 4, ("swarm", None, "library", None), "library")
    return validate_name(p[1]), validate_name(p[3], "behavior name")


def controller_state_key(fleet: str, controller_id: str) -> str:
    """Host: one controller's state: ``swarm/<fleet>/controller/<escaped id>/state``."""
    return f"{_fleet(fleet)}/controller/{escape_controller_id(controller_id)}/state"


def controller_state_selector(fleet: str) -> str:
    """All controllers' states: ``swarm/<fleet>/controller/*/state``."""
    return f"{_fleet(fleet)}/controller/*/state"


def parse_controller_state_key(key: str) -> tuple[str, str]:
    """``swarm/<fleet>/controller/<escaped id>/state`` -> ``(fleet, controller id)``."""
    p = _split(key, 5, ("swarm", None, "controller", None, "state"), "controller state")
    return validate_name(p[1]), unescape_controller_id(p[3])


def train_op_key(fleet: str, session_id: str) -> str:
    """Trainer -> host request (a ``get`` with payload): ``swarm/<fleet>/train/<sid>/op``."""
    return f"{_fleet(fleet)}/train/{validate_id(session_id, 'session id')}/op"


def train_op_selector(fleet: str) -> str:
    """The host's training queryable: ``swarm/<fleet>/train/*/op``."""
    return f"{_fleet(fleet)}/train/*/op"


def train_event_key(fleet: str, session_id: str) -> str:
    """Host -> trainer events of one session: ``swarm/<fleet>/train/<sid>/event``."""
    return f"{_fleet(fleet)}/train/{validate_id(session_id, 'session id')}/event"


def train_event_selector(fleet: str) -> str:
    """Every session's events: ``swarm/<fleet>/train/*/event``."""
    return f"{_fleet(fleet)}/train/*/event"


HOST_QUERYABLES = ("stats", "vocabulary", "library_index", "op")
"""The host's own queryables under ``swarm/<fleet>/host/``."""


def host_key(fleet: str, what: str) -> str:
    """A host queryable: ``swarm/<fleet>/host/<what>``, ``what`` in :data:`HOST_QUERYABLES`
    (``vocabulary``, ``library_index``: catalogues; ``op``: library and session operations)."""
    if what not in HOST_QUERYABLES:
        raise KeyFormatError(f"unknown host queryable {what!r} (known: {HOST_QUERYABLES})")
    return f"{_fleet(fleet)}/host/{what}"


def parse_train_key(key: str) -> tuple[str, str, str]:
    """``swarm/<fleet>/train/<sid>/<op|event>`` -> ``(fleet, sid, kind)``."""
    p = _split(key, 5, ("swarm", None, "train", None, None), "training")
    if p[4] not in ("op", "event"):
        raise KeyFormatError(f"{key!r}: training key kind {p[4]!r} is not 'op' or 'event'")
    return validate_name(p[1]), validate_id(p[3], "session id"), p[4]


# ---------------------------------------------------------------------------------------------
# simulated-world namespace: sim/<world>/...


def _world(world: str) -> str:
    return f"sim/{validate_name(world, 'world name')}"


def sensors_key(world: str, robot_id: str) -> str:
    """Sim (or robot driver) -> agent: ``sim/<world>/robot/<id>/sensors``."""
    return f"{_world(world)}/robot/{validate_id(robot_id, 'robot id')}/sensors"


def actuate_key(world: str, robot_id: str) -> str:
    """Agent -> sim (or driver): ``sim/<world>/robot/<id>/actuate``."""
    return f"{_world(world)}/robot/{validate_id(robot_id, 'robot id')}/actuate"


def sensors_selector(world: str) -> str:
    """Every robot's sensors: ``sim/<world>/robot/*/sensors``."""
    return f"{_world(world)}/robot/*/sensors"


def actuate_selector(world: str) -> str:
    """Every robot's actuation (what the sim subscribes): ``sim/<world>/robot/*/actuate``."""
    return f"{_world(world)}/robot/*/actuate"


def robot_key_selector(world: str, kind: str) -> str:
    """``sim/<world>/robot/*/<kind>`` for ``sensors`` or ``actuate``."""
    if kind not in ROBOT_KINDS:
        raise KeyFormatError(f"robot key kind {kind!r} is not one of {ROBOT_KINDS}")
    return f"{_world(world)}/robot/*/{kind}"


def parse_robot_key(key: str) -> tuple[str, str, str]:
    """``sim/<world>/robot/<id>/<kind>`` -> ``(world, id, kind)``."""
    p = _split(key, 5, ("sim", None, "robot", None, None), "robot")
    if p[4] not in ROBOT_KINDS:
        raise KeyFormatError(f"{key!r}: robot key kind {p[4]!r} is not one of {ROBOT_KINDS}")
    return validate_name(p[1], "world name"), validate_id(p[3], "robot id"), p[4]


def clock_key(world: str) -> str:
    """Sim clock (lockstep ticks): ``sim/<world>/clock``."""
    return f"{_world(world)}/clock"


def snapshot_key(world: str) -> str:
    """World snapshot stream for viewers: ``sim/<world>/snapshot``."""
    return f"{_world(world)}/snapshot"


def key_kind(key: str) -> str:
    """Classify a concrete key for reject accounting: ``state``, ``cmd``, ``library``, ...

    Returns ``"unknown"`` for a key outside the contract rather than raising.
    """
    p = key.split("/") if isinstance(key, str) else []
    if len(p) >= 3 and p[0] == "swarm":
        if p[2] == "alive" and len(p) == 5:
            return "alive"
        if p[2] == "agent" and len(p) == 5 and p[4] in AGENT_KINDS:
            return p[4]
        if p[2] == "hierarchy" and len(p) == 3:
            return "hierarchy"
        if p[2] == "tick" and len(p) == 3:
            return "host_tick"
        if p[2] == "library" and len(p) == 4:
            return "library"
        if p[2] == "controller" and len(p) == 5 and p[4] == "state":
            return "controller_state"
        if p[2] == "host" and len(p) == 4 and p[3] in HOST_QUERYABLES:
            return f"host_{p[3]}"
        if p[2] == "train" and len(p) == 5 and p[4] in ("op", "event"):
            return f"train_{p[4]}"
    if len(p) >= 3 and p[0] == "sim":
        if p[2] == "robot" and len(p) == 5 and p[4] in ROBOT_KINDS:
            return p[4]
        if len(p) == 3 and p[2] in ("clock", "snapshot"):
            return p[2]
    return "unknown"
