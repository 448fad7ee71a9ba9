"""``swarm sim serve`` + ``swarm agent`` as real processes over a ``swarm router``.

Robots move under a commanded behavior, states carry the contract's fields, liveliness tokens
appear and vanish with the agent process, the watchdog makes robots safe and a command clears
it, stale commands are dropped and counted, and SIGTERM ends both processes promptly with 0.
"""

from __future__ import annotations

import threading

import msgpack
import pytest
import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.messages import AgentState, Command, decode_or_count
from swarm_agent.wire.session import QOS_COMMAND, LatestMap, open_session

from .harness import (  # noqa: F401 - fixtures are used by name
    SWARM,
    Proc,
    Procs,
    RouterHandle,
    rejects_line,
    router,
    wait_until,
)

pytestmark = pytest.mark.integration

FLEET, WORLD = "fa", "wa"


class World:
    """A realtime sim and one agent process hosting ``count`` robots, plus a client session."""

    def __init__(self, procs: Procs, rt: RouterHandle, count: int, *agent_args: str) -> None:
        z = ["--mode", "client", "--connect", rt.endpoint]
        self.procs = procs
        self.sim = procs.spawn(
            [*SWARM, "sim", "serve", "--world", WORLD, "--rate", "20", "--seed", "2", *z], "sim"
        )
        self.sim.wait_for_line("SIM_READY", 30)
        self.agent = procs.spawn(
            [*SWARM, "agent", "--fleet", FLEET, "--count", str(count), "--hardware",
             f"sim:{WORLD}", *agent_args, *z],
            "agent",
        )  # fmt: skip
        line = self.agent.wait_for_line("AGENT_READY", 30)
        self.ids = line.split("ids=", 1)[1].split(",")
        self.states: LatestMap[AgentState] = LatestMap()
        self.raw: LatestMap[bytes] = LatestMap()
        self.counter = RejectCounter()

    def on_state(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        msg = decode_or_count(AgentState, sample.payload, self.counter, key)
        if msg is not None:
            self.states.put(msg.id, msg)
            self.raw.put(msg.id, sample.payload.to_bytes())

    def command(self, s: zenoh.Session, rid: str, seq: int, behavior: str, **kw: object) -> None:
        cmd = Command(seq, behavior, issued_by="test", ts=0.0, **kw)  # type: ignore[arg-type]
        s.put(keys.agent_cmd_key(FLEET, rid), cmd.to_wire(), **QOS_COMMAND.put_kwargs())

    def all_states(self, pred: object) -> bool:
        snap = self.states.snapshot()
        return len(snap) == len(self.ids) and all(pred(st) for st in snap.values())  # type: ignore[operator]


def _rejects(proc: Proc) -> dict[str, object]:
    return rejects_line(proc.log())


def test_robots_move_publish_states_and_tokens_follow_the_process(
    procs: Procs,
    router: RouterHandle,  # noqa: F811
) -> None:
    w = World(procs, router, 3, "--watchdog", "0")
    alive: set[str] = set()
    lock = threading.Lock()

    def on_token(sample: zenoh.Sample) -> None:
        _, _, aid = keys.parse_alive_key(str(sample.key_expr))
        with lock:
            (alive.add if sample.kind == zenoh.SampleKind.PUT else alive.discard)(aid)

    with open_session(router.options()) as s:
        tok = s.liveliness().declare_subscriber(keys.alive_selector(FLEET), on_token, history=True)
        sub = s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), w.on_state)
        assert wait_until(lambda: alive == set(w.ids), 10), alive
        assert wait_until(lambda: w.all_states(lambda st: st.status == "idle"), 10)
        start = {a: w.states.get(a).pose for a in w.ids}  # type: ignore[union-attr]
        for k, rid in enumerate(w.ids):
            w.command(s, rid, 1 + k, "Wander")
        assert wait_until(
            lambda: w.all_states(
                lambda st: st.cmd_seq >= 1 and st.stack[:1] == ("Wander",) and st.status == "ok"
            ),
            10,
        ), w.states.snapshot()

        def moved() -> bool:
            snap = w.states.snapshot()
            return all(
                abs(snap[a].pose[0] - start[a][0]) + abs(snap[a].pose[1] - start[a][1]) > 5.0
                for a in w.ids
            )

        assert wait_until(moved, 15), (start, w.states.snapshot())
        st = w.states.get(w.ids[0])
        assert st is not None and st.type == w.ids[0].rsplit("-", 1)[0]
        assert set(st.flags) == {"done", "failed", "safe"} and st.flags["safe"] is False
        assert st.tick > 0 and len(st.pose) == 3
        raw = msgpack.unpackb(w.raw.get(w.ids[0]))
        assert raw["x_rejects"] == 0  # the reject total rides along as an extension field
        # SIGTERM: both exit 0 promptly (sessions closed), and the tokens vanish
        assert procs.stop(w.agent, timeout=3.0) == 0, w.agent.log()
        assert wait_until(lambda: not alive, 10), alive
        assert procs.stop(w.sim, timeout=3.0) == 0, w.sim.log()
        sub.undeclare()
        tok.undeclare()
    assert _rejects(w.agent)["commands_applied"] == 3
    assert w.counter.total == 0


def test_watchdog_goes_safe_and_a_new_command_clears_it(
    procs: Procs,
    router: RouterHandle,  # noqa: F811
) -> None:
    w = World(procs, router, 2, "--watchdog", "1")
    with open_session(router.options()) as s:
        sub = s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), w.on_state)
        assert wait_until(lambda: w.all_states(lambda st: st.status == "idle"), 10)
        for rid in w.ids:
            w.command(s, rid, 1, "Wander")
        assert wait_until(lambda: w.all_states(lambda st: st.status == "safe:watchdog"), 10)
        assert w.all_states(lambda st: st.stack[:1] == ("Stop",) and st.flags["safe"])
        # In realtime mode the sim may still step the tick of the trip with the last Wander
        # actuation (the Stop arrives a tick late): measure from two ticks later.
        t_safe = {a: w.states.get(a).tick for a in w.ids}  # type: ignore[union-attr]
        assert wait_until(lambda: w.all_states(lambda st: st.tick >= t_safe[st.id] + 2), 10)
        p0 = {a: w.states.get(a).pose for a in w.ids}  # type: ignore[union-attr]
        t0 = {a: w.states.get(a).tick for a in w.ids}  # type: ignore[union-attr]
        assert wait_until(lambda: w.all_states(lambda st: st.tick >= t0[st.id] + 5), 10)
        # stopped robots stay put (up to a nudge from a passing body)
        for a in w.ids:
            p = w.states.get(a).pose  # type: ignore[union-attr]
            assert abs(p[0] - p0[a][0]) + abs(p[1] - p0[a][1]) < 1.0
        for rid in w.ids:
            w.command(s, rid, 2, "Wander", ttl=30.0)
        assert wait_until(
            lambda: w.all_states(
                lambda st: st.status == "ok" and st.cmd_seq == 2 and st.stack[:1] == ("Wander",)
            ),
            10,
        ), w.states.snapshot()
        sub.undeclare()
    assert procs.stop(w.agent, timeout=3.0) == 0
    assert _rejects(w.agent)["watchdog_trips"] >= 1


def test_stale_commands_are_dropped_and_counted(
    procs: Procs,
    router: RouterHandle,  # noqa: F811
) -> None:
    w = World(procs, router, 1, "--watchdog", "0")
    rid = w.ids[0]
    with open_session(router.options()) as s:
        sub = s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), w.on_state)
        assert wait_until(lambda: w.all_states(lambda st: st.status == "idle"), 10)
        w.command(s, rid, 5, "Wander")
        assert wait_until(lambda: w.all_states(lambda st: st.cmd_seq == 5), 10)
        w.command(s, rid, 3, "Stop")  # older than the applied one
        w.command(s, rid, 5, "Stop")  # a repeat of the applied number
        t0 = w.states.get(rid).tick  # type: ignore[union-attr]
        assert wait_until(lambda: w.all_states(lambda st: st.tick >= t0 + 10), 10)
        st = w.states.get(rid)
        assert st is not None and st.cmd_seq == 5 and st.stack[:1] == ("Wander",)
        sub.undeclare()
    assert procs.stop(w.agent, timeout=3.0) == 0
    stats = _rejects(w.agent)
    assert stats["stale_commands"] == 2 and stats["commands_applied"] == 1
