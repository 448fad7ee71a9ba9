"""Hostile payloads per key type, each one checked to be a reject before it is sent.

:func:`hostile` turns one valid message of a key type into ``n`` payloads the receiving process
must reject: random bytes, msgpack that is not a map, the message under another version or
tag, a field missing, an unknown field, a field out of its range or of the wrong type (seq
2^63-1, NaN, a 5,000-element list, a 300-character id...), the id or name contradicting its
key, truncated bytes, and now and then a payload over the type's size cap. Each candidate is
decoded here first with the receiving process's own decoder; one it would accept (a mutation
that stays in range) is dropped and another drawn, so every payload sent is a reject and the
processes' reject counters must rise by exactly what was sent.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from typing import Any

import msgpack
import numpy as np

from sim_bridge.net_hardware import decode_actuate, decode_sensors
from swarm_agent.wire import RejectCounter
from swarm_agent.wire.messages import Message, decode_or_count

__all__ = ["Verifier", "hostile", "verifier"]

_QUIET = logging.getLogger("tests.faults.fuzz.scratch")
_QUIET.disabled = True  # the local check of each candidate is not news

Verifier = Callable[[bytes], bool]
"""True when the receiving process rejects the payload."""

_TAGS = ("state", "cmd", "role", "hierarchy", "library", "sensors", "actuate", "host_tick",
         "train_req", "host_req", "snapshot", "clock")  # fmt: skip
_BAD_VALUES: tuple[Any, ...] = (
    2**63 - 1, -(2**63), 2**64 - 1, -1, -(2**40), math.nan, math.inf, -math.inf, 1e300, -1e300,
    "", "x" * 300, "Evil:1", "a/b", "*", [], {}, [0] * 5000, {f"k{i}": 0 for i in range(600)},
    None, True, b"\x00bin", [[[[[[[[[[1]]]]]]]]]], {"nested": {"deep": {"er": [1, 2, {}]}}},
)  # fmt: skip


def verifier(cls: type[Message], key: str, expect: Mapping[str, Any] | None = None) -> Verifier:
    """Whether the process listening on ``key`` rejects a payload, by its own decoder."""
    scratch = RejectCounter()
    if cls.TAG == "sensors":
        eid = None if expect is None else expect.get("id")
        return lambda b: decode_sensors(b, scratch, key, eid) is None
    if cls.TAG == "actuate":
        eid = None if expect is None else expect.get("id")
        return lambda b: decode_actuate(b, scratch, key, eid) is None
    return lambda b: decode_or_count(cls, b, scratch, key, expect=expect, logger=_QUIET) is None


def _pack(m: Any) -> bytes:
    return bytes(msgpack.packb(m, use_bin_type=True))


def _candidate(rng: np.random.Generator, template: dict[str, Any], max_bytes: int,
               id_field: str | None) -> bytes:  # fmt: skip
    k = int(rng.integers(0, 100))
    fields = [f for f in template if f not in ("v", "t")]
    if k < 8:
        return bytes(rng.integers(0, 256, size=int(rng.integers(0, 200)), dtype=np.uint8))
    if k < 12:
        return _pack(_BAD_VALUES[int(rng.integers(0, len(_BAD_VALUES)))])
    m = dict(template)
    if k < 17:
        m["v"] = int(rng.choice([0, 2, 99, -1]))
    elif k < 22:
        m["t"] = str(rng.choice([t for t in _TAGS if t != template["t"]]))
    elif k < 30 and fields:
        m.pop(str(rng.choice(fields)))
    elif k < 36:
        m[f"evil{int(rng.integers(0, 1000))}"] = True
    elif k < 42 and id_field is not None:
        m[id_field] = f"someone-{int(rng.integers(0, 10**6))}"
    elif k < 48:
        b = _pack(template)
        return b[: int(rng.integers(0, max(1, len(b) - 1)))]
    elif k < 49 and max_bytes <= 1 << 20:
        return b"\x80" + b"\x00" * max_bytes  # over the size cap
    elif fields:
        for _ in range(int(rng.integers(1, 3))):  # 1-2 fields out of range or of a wrong type
            m[str(rng.choice(fields))] = _BAD_VALUES[int(rng.integers(0, len(_BAD_VALUES)))]
    return _pack(m)


def hostile(
    template: Message,
    rejects: Verifier,
    rng: np.random.Generator,
    n: int,
    *,
    id_field: str | None = None,
    unique: int = 2000,
) -> list[bytes]:
    """``n`` payloads (``unique`` distinct ones, cycled) that ``rejects`` says are rejects."""
    t = dict(msgpack.unpackb(template.to_wire(), raw=False))  # with its "v" and "t"
    max_bytes = template.LIMITS.max_bytes
    pool: list[bytes] = []
    tries = 0
    while len(pool) < min(n, unique):
        tries += 1
        if tries > 50 * unique:
            raise RuntimeError(f"{template.TAG}: too few rejects among {tries} candidates")
        b = _candidate(rng, t, max_bytes, id_field)
        if rejects(b):
            pool.append(b)
    return [pool[i % len(pool)] for i in range(n)]


# -- a flood on a running fleet -------------------------------------------------------------------


def _wire_messages(aid: str, atype: str) -> dict[str, Message]:
    from swarm_agent.wire.messages import Actuate, Command, Role, Sensors

    return {
        "cmd": Command(1, "Wander", issued_by="fuzz", ts=0.0),
        "role": Role(aid, atype, 1),
        "sensors": Sensors(aid, atype, 0, (1.0, 2.0, 0.0)),
        "actuate": Actuate(aid, 0),
    }


def flood(ff: Any, n: int, seed: int, *, max_pending: int, batch: int = 400) -> dict[str, Any]:
    """Send ``n`` hostile messages per key type into the running fleet ``ff``
    (:class:`tests.faults.scenarios.FaultFleet`): per robot ``cmd``, ``role``, ``sensors`` and
    ``actuate`` (``n`` spread over the robots), ``state`` of a ghost id, ``hierarchy``,
    ``host_tick``, ``library``, ``train_op`` and ``host_op`` queries, and ``alive``: half
    liveliness tokens with keys outside the contract, half ghosts' tokens (valid keys, no agent:
    pending, the oldest forgotten past ``max_pending``). Returns what each process must have
    counted: ``agents`` (id -> kind -> n), ``sim`` and ``host`` (kind -> n), plus ``sent`` per
    key type, ``replies`` to the queries and the ``tokens`` still declared (undeclare them)."""
    import zenoh

    from swarm_agent.wire import keys
    from swarm_agent.wire.messages import (
        AgentState,
        HierarchySnapshot,
        HostRequest,
        HostTick,
        LibraryEntry,
        TrainRequest,
    )

    rng = np.random.default_rng(seed)
    s, fleet, world = ff.session, ff.fleet.name, ff.fleet.world
    block = {"congestion_control": zenoh.CongestionControl.BLOCK}
    robots = sorted(ff.robots)
    sent: dict[str, int] = {}
    agents: dict[str, dict[str, int]] = {a: {} for a in robots}
    sim: dict[str, int] = {}
    host: dict[str, int] = {}

    def put_all(kind: str, key: str, payloads: list[bytes]) -> None:
        for b in payloads:
            s.put(key, b, **block)
        sent[kind] = sent.get(kind, 0) + len(payloads)

    # per-robot keys: each robot's own process (actuate: the sim) counts its share
    for i, aid in enumerate(robots):
        share = n // len(robots) + (1 if i < n % len(robots) else 0)
        msgs = _wire_messages(aid, ff.robots[aid])
        for kind, key, expect in (
            ("cmd", keys.agent_cmd_key(fleet, aid), None),
            ("role", keys.agent_role_key(fleet, aid), {"id": aid}),
            ("sensors", keys.sensors_key(world, aid), {"id": aid}),
            ("actuate", keys.actuate_key(world, aid), {"id": aid}),
        ):
            msg = msgs[kind]
            check = verifier(type(msg), key, expect)
            idf = "id" if expect else None
            pay = hostile(msg, check, rng, share, id_field=idf, unique=2000 // len(robots) + 1)
            put_all(kind, key, pay)
            if kind == "actuate":
                sim[kind] = sim.get(kind, 0) + share
            else:
                agents[aid][kind] = share
    # keys every agent listens to (state: the host too)
    shared: list[tuple[str, str, Message, dict[str, Any] | None, str | None]] = [
        ("state", keys.agent_state_key(fleet, "ghost-0"),
         AgentState("ghost-0", "infantry", 1, 0.0), {"id": "ghost-0"}, "id"),
        ("hierarchy", keys.hierarchy_key(fleet), HierarchySnapshot(1, None), None, None),
        ("host_tick", keys.host_tick_key(fleet), HostTick(1, 0.0), None, None),
        ("library", keys.library_key(fleet, "Fuzz"),
         LibraryEntry.create("Fuzz", 1, "hfa", {"name": "Fuzz"}), {"name": "Fuzz"}, "name"),
    ]  # fmt: skip
    for kind, key, msg, expect, idf in shared:
        put_all(kind, key, hostile(msg, verifier(type(msg), key, expect), rng, n, id_field=idf))
        for aid in robots:
            agents[aid][kind] = n
    host["state"] = n
    # queries: each answered with a failure, counted by the host
    replies = 0
    for kind, key, msg, expect, idf in (
        ("train_op", keys.train_op_key(fleet, "fz"), TrainRequest("fz", "fit", {}),
         {"sid": "fz"}, "sid"),
        ("host_op", keys.host_key(fleet, "op"), HostRequest("behavior", {"name": "X"}), None,
         None),
    ):  # fmt: skip
        pay = hostile(msg, verifier(type(msg), key, expect), rng, n, id_field=idf)
        for lo in range(0, n, batch):  # under the host's query ring (1024): none is dropped
            pending = [s.get(key, payload=b, timeout=20.0) for b in pay[lo : lo + batch]]
            for h in pending:
                replies += sum(1 for r in h if r.ok is not None)
        sent[kind] = n
        host[kind] = n
    # liveliness: keys outside the contract, and ghosts' tokens past the pending bound
    live = s.liveliness()
    tokens = []
    bad = n // 2
    for i in range(bad):
        atype = str(rng.choice(["Infantry", "x" * 40, "9lives", "in-fantry", "a.b"]))
        key = f"swarm/{fleet}/alive/{atype}/bad-{i}"
        try:
            keys.parse_alive_key(key)
        except keys.KeyFormatError:
            pass
        else:
            raise AssertionError(f"{key} is a valid key")
        tokens.append(live.declare_token(key))
    for i in range(n - bad):
        tokens.append(live.declare_token(keys.alive_key(fleet, "infantry", f"ghost-{i}")))
    sent["alive"] = n
    # the ghosts past the bound are forgotten, counted; so may be a real agent that was pending
    # again meanwhile (dropped by state age on a loaded machine): it comes back by its states
    host["alive"] = bad + max(0, (n - bad) - max_pending)
    host["alive/invalid"] = bad
    return {"agents": agents, "sim": sim, "host": host, "sent": sent, "replies": replies,
            "tokens": tokens}  # fmt: skip
