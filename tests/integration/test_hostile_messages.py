"""Well-formed but hostile messages (issue 16) against real processes on loopback.

Each message passes the generic shape checks (right tag, right fields, finite numbers) but
carries a value out of any sane range. The process must reject it, count it and keep running.
"""

from __future__ import annotations

import threading

import msgpack
import pytest
import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.codec import PROTOCOL_VERSION
from swarm_agent.wire.messages import Command
from swarm_agent.wire.session import QOS_COMMAND, open_session

from .harness import (  # noqa: F401 - fixtures are used by name
    SWARM,
    Procs,
    RouterHandle,
    rejects_line,
    router,
    start_sim_and_wanderers,
    wait_until,
)

pytestmark = pytest.mark.integration

FLEET, WORLD = "fh", "wh"


def _sensors(rid: str, rtype: str, tick: int, extra: dict[str, float]) -> bytes:
    # packed by hand: Sensors.to_wire() would refuse the out-of-range values we send
    return msgpack.packb(
        {
            "v": PROTOCOL_VERSION, "t": "sensors", "id": rid, "type": rtype, "tick": tick,
            "pose": [1.0, 2.0, 0.0], "vel": [0.0, 0.0], "health": 1.0, "max_health": 1.0,
            "disabled": False, "perception": [], "extra": extra,
        }
    )  # fmt: skip


def test_sensors_with_huge_team_attached_or_tick_are_counted_not_fatal(
    procs: Procs,
    router: RouterHandle,  # noqa: F811
) -> None:
    sim, agent, (rid,) = start_sim_and_wanderers(procs, router, FLEET, WORLD, 1)
    last: dict[str, dict[str, object]] = {}
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        m = msgpack.unpackb(sample.payload.to_bytes())
        with lock:
            last["s"] = m

    with open_session(router.options()) as s:
        sub = s.declare_subscriber(keys.agent_state_key(FLEET, rid), on_state)
        assert wait_until(lambda: "s" in last, 15)
        with lock:
            rtype, tick0 = str(last["s"]["type"]), int(last["s"]["tick"])  # type: ignore[call-overload]
        hostile = [
            _sensors(rid, rtype, tick0 + 50, {"team": 1e300}),
            _sensors(rid, rtype, tick0 + 51, {"attached": 1e300}),
            _sensors(rid, rtype, tick0 + 52, {"team": 2.0**63}),
            _sensors(rid, rtype, 2**63 - 1, {}),
        ]
        for payload in hostile:
            s.put(keys.sensors_key(WORLD, rid), payload, **QOS_COMMAND.put_kwargs())

        def progressed() -> bool:
            with lock:
                st = last["s"]
                return int(st["tick"]) > tick0 + 60 and int(st["x_rejects"]) >= len(hostile)  # type: ignore[call-overload]

        assert wait_until(progressed, 15), (last, agent.log()[-2000:])
        sub.undeclare()
    assert agent.popen.poll() is None, agent.log()[-3000:]
    assert procs.stop(agent, timeout=3.0) == 0, agent.log()[-3000:]
    kinds = rejects_line(agent.log())["rejects"]
    assert kinds.get("sensors", 0) >= len(hostile), kinds
    procs.stop(sim, timeout=3.0)


def test_stale_commands_from_anyone_do_not_feed_the_watchdog(
    procs: Procs,
    router: RouterHandle,  # noqa: F811
) -> None:
    """One fresh command (the host), then the host dies and a client replays stale commands
    with a huge ttl: the robot still goes safe within its watchdog."""
    z = ["--mode", "client", "--connect", router.endpoint]
    agent = procs.spawn(
        [*SWARM, "agent", "--fleet", FLEET, "--id", "bot1", "--type", "infantry",
         "--hardware", "swarm_agent.drivers:LoopbackDriver", "--rate", "20",
         "--watchdog", "1", *z],
        "agent",
    )  # fmt: skip
    agent.wait_for_line("AGENT_READY", 30)
    last: dict[str, dict[str, object]] = {}
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        with lock:
            last["s"] = msgpack.unpackb(sample.payload.to_bytes())

    def state() -> dict[str, object]:
        with lock:
            return dict(last.get("s", {}))

    key = keys.agent_cmd_key(FLEET, "bot1")
    with open_session(router.options()) as s:
        sub = s.declare_subscriber(keys.agent_state_key(FLEET, "bot1"), on_state)
        assert wait_until(lambda: state(), 15)
        s.put(key, Command(100, "Wander", ttl=1.0).to_wire(), **QOS_COMMAND.put_kwargs())
        assert wait_until(lambda: state().get("cmd_seq") == 100, 10), state()
        stop = threading.Event()

        def replay() -> None:  # the host is gone; someone replays old commands
            # the longest ttl the wire allows (1e9 is a decode reject now: test_wire_ranges)
            stale = Command(50, "Wander", issued_by="host", ttl=3600.0).to_wire()
            while not stop.is_set():
                s.put(key, stale, **QOS_COMMAND.put_kwargs())
                stop.wait(0.05)

        t = threading.Thread(target=replay)
        t.start()
        try:
            safe = wait_until(lambda: state().get("status") == "safe:watchdog", 8)
        finally:
            stop.set()
            t.join()
        assert safe, state()
        sub.undeclare()
    assert procs.stop(agent, timeout=3.0) == 0, agent.log()[-3000:]
    report = rejects_line(agent.log())
    assert report["watchdog_trips"] >= 1 and report["stale_commands"] > 0, report
