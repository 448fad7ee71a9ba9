"""Garbage on every key ``swarm agent`` and ``swarm sim serve`` listen to: both keep working.

Random bytes, random msgpack maps and well-formed messages of the wrong schema (a Command on a
Sensors key, a Sensors on a cmd key, a state whose id contradicts its key...) go to cmd, role,
hierarchy, library/**, the host tick, other agents' state, sensors, actuate, the clock and the
info queryable. Afterwards both processes are alive, robots still move, the reject counters
rose (``x_rejects`` in states and clocks while running, ``REJECTS`` lines at exit) and SIGTERM
still ends both with 0.
"""

from __future__ import annotations

import threading

import msgpack
import numpy as np
import pytest
import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.messages import (
    Actuate,
    AgentState,
    Command,
    HostTick,
    LibraryEntry,
    Role,
    Sensors,
)
from swarm_agent.wire.session import QOS_COMMAND, open_session

from .harness import (  # noqa: F401 - fixtures are used by name
    Proc,
    Procs,
    RouterHandle,
    rejects_line,
    router,
    start_sim_and_wanderers,
    wait_until,
)

pytestmark = pytest.mark.integration

FLEET, WORLD = "fz", "wz"


def _random_value(rng: np.random.Generator, depth: int = 0) -> object:
    k = int(rng.integers(0, 8 if depth < 3 else 5))
    if k == 0:
        return int(rng.integers(-(2**40), 2**40))
    if k == 1:
        return float(rng.normal() * 1e3)
    if k == 2:
        return "".join(chr(int(c)) for c in rng.integers(32, 127, size=int(rng.integers(0, 12))))
    if k == 3:
        return bool(rng.integers(0, 2))
    if k == 4:
        return None
    if k == 5:
        return bytes(rng.integers(0, 256, size=int(rng.integers(0, 16)), dtype=np.uint8))
    if k == 6:
        return [_random_value(rng, depth + 1) for _ in range(int(rng.integers(0, 5)))]
    return {f"k{i}": _random_value(rng, depth + 1) for i in range(int(rng.integers(0, 5)))}


def _garbage(rng: np.random.Generator, wrong: list[bytes]) -> list[bytes]:
    """Random bytes, random msgpack maps (some with a plausible header) and wrong messages."""
    out = [bytes(rng.integers(0, 256, size=int(rng.integers(0, 300)), dtype=np.uint8))]
    m = {f"f{i}": _random_value(rng) for i in range(int(rng.integers(0, 6)))}
    out.append(msgpack.packb(m, use_bin_type=True))
    for tag in ("state", "cmd", "sensors", "actuate", "host_tick", "library", "role"):
        out.append(msgpack.packb({"v": 1, "t": tag, **m}, use_bin_type=True))
    out.append(b"\xc1")  # a reserved msgpack byte
    out.append(msgpack.packb([1, 2, 3]))
    out.extend(wrong)
    return out


def _rejects(proc: Proc) -> dict[str, object]:
    return rejects_line(proc.log())


def test_agent_and_sim_survive_garbage_on_every_key(
    procs: Procs,
    router: RouterHandle,  # noqa: F811
) -> None:
    sim, agent, ids = start_sim_and_wanderers(procs, router, FLEET, WORLD, 2)
    raw_state: dict[str, dict[str, object]] = {}
    clock_rejects: list[int] = []
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        try:
            m = msgpack.unpackb(sample.payload.to_bytes())
        except Exception:
            return  # our own garbage on the state keys
        if isinstance(m, dict) and m.get("id") in ids and "x_rejects" in m:
            with lock:
                raw_state[str(m["id"])] = m

    def on_clock(sample: zenoh.Sample) -> None:
        try:
            m = msgpack.unpackb(sample.payload.to_bytes())
        except Exception:
            return
        if isinstance(m, dict) and isinstance(m.get("x_rejects"), int):
            with lock:
                clock_rejects.append(m["x_rejects"])

    rng = np.random.default_rng(1234)
    valid_cmd = Command(1, "Wander", issued_by="fuzz", ts=0.0).to_wire()
    valid_sensors = Sensors("ghost", "infantry", 0, (1.0, 2.0, 0.0)).to_wire()
    lying_state = AgentState("ghost", "infantry", 1, 0.0).to_wire()  # id contradicts its key
    lying_actuate = Actuate("ghost", 0).to_wire()
    bad_lib = LibraryEntry.create("X", 1, "hfa", {"name": "X"}).to_map()
    bad_lib["sha256"] = "0" * 64
    bad_lib_bytes = msgpack.packb({"v": 1, "t": "library", **bad_lib})
    with open_session(router.options()) as s:
        sub = s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), on_state)
        clk = s.declare_subscriber(keys.clock_key(WORLD), on_clock)
        assert wait_until(lambda: set(raw_state) == set(ids), 10)
        with lock:
            start = {a: tuple(raw_state[a]["pose"]) for a in ids}  # type: ignore[arg-type]
        targets: list[tuple[str, list[bytes]]] = [
            (keys.host_tick_key(FLEET), [valid_cmd]),
            (keys.hierarchy_key(FLEET), [valid_cmd, HostTick(1, 0.0).to_wire()]),
            (keys.library_key(FLEET, "X"), [valid_cmd, bad_lib_bytes]),
            (keys.agent_state_key(FLEET, "other"), [lying_state, valid_cmd]),
            (keys.clock_key(WORLD), [valid_cmd]),
        ]
        for rid in ids:
            targets += [
                (keys.agent_cmd_key(FLEET, rid), [valid_sensors, Role(rid, "x", 0).to_wire()]),
                (keys.agent_role_key(FLEET, rid), [valid_cmd, Role("ghost", "x", 0).to_wire()]),
                (keys.sensors_key(WORLD, rid), [valid_cmd, valid_sensors]),  # id mismatch too
                (keys.actuate_key(WORLD, rid), [valid_cmd, lying_actuate]),
            ]
        sent = queries = 0
        for _ in range(5):
            for key, wrong in targets:
                for payload in _garbage(rng, wrong):
                    s.put(key, payload, **QOS_COMMAND.put_kwargs())
                    sent += 1
            for payload in _garbage(rng, []):  # the info queryable ignores query payloads
                assert list(s.get(f"sim/{WORLD}/info", payload=payload, timeout=2.0))
                queries += 1
        # both still work: states keep coming, robots keep moving, counters rose
        with lock:
            ticks0 = {a: int(raw_state[a]["tick"]) for a in ids}  # type: ignore[call-overload]

        def progressed() -> bool:
            with lock:
                return all(
                    int(raw_state[a]["tick"]) > ticks0[a] + 10  # type: ignore[call-overload]
                    and int(raw_state[a]["x_rejects"]) > 0  # type: ignore[call-overload]
                    for a in ids
                ) and bool(clock_rejects and clock_rejects[-1] > 0)

        assert wait_until(progressed, 15), (raw_state, clock_rejects[-3:])
        with lock:
            end = {a: tuple(raw_state[a]["pose"]) for a in ids}  # type: ignore[arg-type]
        assert any(abs(end[a][0] - start[a][0]) + abs(end[a][1] - start[a][1]) > 1 for a in ids)
        sub.undeclare()
        clk.undeclare()
    assert agent.popen.poll() is None and sim.popen.poll() is None
    assert procs.stop(agent, timeout=3.0) == 0, agent.log()
    assert procs.stop(sim, timeout=3.0) == 0, sim.log()
    a, sm = _rejects(agent), _rejects(sim)
    kinds = a["rejects"]
    assert isinstance(kinds, dict)
    for kind in ("cmd", "role", "host_tick", "hierarchy", "library", "state", "sensors"):
        assert kinds.get(kind, 0) > 0, (kind, kinds)
    sim_kinds = sm["rejects"]
    assert isinstance(sim_kinds, dict) and sim_kinds.get("actuate", 0) > 0, sim_kinds
    assert sm["info_queries"] > queries  # each garbage query answered (+ the agent's own)
    assert sent > 500
