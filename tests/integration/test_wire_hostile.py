"""Well-formed but forged host-only messages against a real fleet on loopback (issue 16 items
14 and 18, the forged-MAX_SEQ lock): router, host, sim and four agents; a client that is not
the host puts a library entry with a huge version, a command at MAX_SEQ, a role and a
snapshot that contradict the hierarchy. The robots count each, keep following the host, and
run the host's version of the behavior again within a heartbeat or two."""

from __future__ import annotations

import threading
from typing import Any

import msgpack
import zenoh

from swarm_agent.wire import keys
from swarm_agent.wire.messages import (
    MAX_SEQ,
    AgentState,
    Command,
    HierarchySnapshot,
    LibraryEntry,
    Role,
)
from swarm_agent.wire.session import QOS_BULK, QOS_COMMAND
from swarm_cli.testing import FleetFactory
from tests.integration.harness import REPO, rejects_line, wait_until

FLEET, WORLD = "small", "hworld"  # deploy/fleets/small.toml's fleet, in a world of its own


class Watch:
    def __init__(self, s: zenoh.Session) -> None:
        self.lock = threading.Lock()
        self.states: dict[str, AgentState] = {}
        self.rejects: dict[str, int] = {}  # x_rejects: the agent's reject total
        self.snap: HierarchySnapshot | None = None
        self.subs = [
            s.declare_subscriber(keys.agent_key_selector(FLEET, "state"), self._state),
            s.declare_subscriber(keys.hierarchy_key(FLEET), self._snap),
        ]

    def _state(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        st = AgentState.from_wire(data)
        with self.lock:
            self.states[st.id] = st
            self.rejects[st.id] = int(msgpack.unpackb(data).get("x_rejects", 0))

    def _snap(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.snap = HierarchySnapshot.from_wire(sample.payload.to_bytes())

    def rejected(self, aid: str) -> int:
        with self.lock:
            return self.rejects.get(aid, 0)

    def state(self, aid: str) -> AgentState | None:
        with self.lock:
            return self.states.get(aid)

    def close(self) -> None:
        for sub in self.subs:
            sub.undeclare()


def test_forged_host_messages_are_counted_and_the_fleet_keeps_following_its_host(
    swarm_fleet: FleetFactory,
) -> None:
    # plain TCP even under --swarm-secure: a client that is not the host may put anything
    fleet = swarm_fleet(REPO / "deploy/fleets/small.toml", world=WORLD, cwd=REPO, secure=False)
    s = fleet.session
    w = Watch(s)

    def running() -> bool:
        st = w.state("infantry-0")
        return st is not None and st.version > 0 and bool(st.stack)

    assert wait_until(running, 30), w.state("infantry-0")
    assert wait_until(lambda: w.snap is not None and w.snap.root is not None, 10)
    st = w.state("infantry-0")
    assert st is not None
    name, host_version = st.stack[0], st.version
    real = next(
        LibraryEntry.from_wire(r.ok.payload.to_bytes())
        for r in s.get(keys.library_key(FLEET, name), timeout=5)
        if r.ok is not None
    )
    assert real.version == host_version

    # 1. a library entry with a huge version (it replaced the behavior for good before)
    doc: dict[str, Any] = dict(real.doc, doc="forged")
    forged = LibraryEntry.create(name, 2**31 - 1, real.kind, doc)
    s.put(keys.library_key(FLEET, name), forged.to_wire(), **QOS_BULK.put_kwargs())
    # 2. a command at the top of the seq range (it locked the host out for good)
    lock = Command(MAX_SEQ, "Stop", issued_by="host")
    s.put(keys.agent_cmd_key(FLEET, "infantry-0"), lock.to_wire(),
          **QOS_COMMAND.put_kwargs())  # fmt: skip
    # 3. a role and 4. a snapshot that contradict the host's hierarchy
    assert w.snap is not None
    v = w.snap.version
    s.put(keys.agent_role_key(FLEET, "infantry-1"),
          Role("infantry-1", "infantry", v, "0", 0, 7, "Squad@0").to_wire(),
          **QOS_COMMAND.put_kwargs())  # fmt: skip
    bad = {
        "type": "Squad", "path": "0",
        "groups": [{"index": 0, "of": "spotter", "kind": "agent", "min": 0, "pref": 1,
                    "max": 4, "members": ["infantry-0"]}],
    }  # fmt: skip
    s.put(keys.hierarchy_key(FLEET),
          HierarchySnapshot(v, bad, {"spotter": 1}, {}).to_wire(),
          **QOS_BULK.put_kwargs())  # fmt: skip

    # each forgery is counted (x_rejects rides in every state): the seq, the snapshot
    # and, at the next heartbeat, the library version the host did not issue
    assert wait_until(lambda: w.rejected("infantry-0") >= 3, 15), w.rejected("infantry-0")
    assert wait_until(lambda: w.rejected("infantry-1") >= 1, 15)

    # the robot runs the host's version again (a heartbeat is 1 s) and its commands
    # still come from the host: the forged seq was never applied
    def healed() -> bool:
        st = w.state("infantry-0")
        return st is not None and st.version == host_version and st.cmd_seq < MAX_SEQ

    assert wait_until(healed, 10), w.state("infantry-0")
    w.close()
    codes = fleet.stop()  # the agents print their REJECTS line on exit
    inf0 = rejects_line("\n".join(fleet.log("agent infantry-0")))
    inf1 = rejects_line("\n".join(fleet.log("agent infantry-1")))
    assert inf0["seq_ahead"] >= 1, inf0
    assert inf0["library_rolled_back"] >= 1, inf0
    assert inf0["hierarchy_refused"] >= 1, inf0
    assert inf1["roles_refused"] >= 1, inf1
    assert all(c == 0 for c in codes.values()), codes  # nothing died
