"""Host-only messages on the agent side (issue 16 items 14, 18 and the forged-MAX_SEQ lock):
a robot accepts a Command, Role, HostTick or hierarchy snapshot only when it passes the plain
profile's checks (docs/protocol.md, "Host-only messages"), and only what it accepts feeds its
watchdog. Also: the agent's per-id state of other agents is bounded (item 4)."""

from __future__ import annotations

import threading
from typing import Any

import zenoh

from swarm_agent.agent_link import MAX_PEER_STATES, AgentLink
from swarm_agent.agent_process import AgentProcess
from swarm_agent.drivers import DriverOptions, LoopbackDriver
from swarm_agent.wire import keys
from swarm_agent.wire.codec import RejectCounter
from swarm_agent.wire.messages import (
    MAX_SEQ,
    AgentState,
    Command,
    HierarchySnapshot,
    HostTick,
    Role,
)
from swarm_agent.wire.session import FifoInbox, LatestMap, LatestSlot

NOW = 1.8e9  # the robots' wall clock, s


class FakeLink:
    """The parts of AgentLink the agent's main loop reads (no network)."""

    def __init__(self) -> None:
        self.wake = threading.Event()
        self.commands: FifoInbox[tuple[int, Command]] = FifoInbox(64)
        self.roles: LatestMap[Role] = LatestMap()
        self.host_tick: LatestSlot[HostTick] = LatestSlot()
        self.hierarchy: LatestSlot[HierarchySnapshot] = LatestSlot()
        self.library: FifoInbox[Any] = FifoInbox(64)
        self.states: LatestMap[AgentState] = LatestMap()
        self.want_state = None

    def fetch_library(self, name: str | None, timeout: float = 1.0) -> None:
        pass


class Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _proc(n: int = 2) -> tuple[AgentProcess, FakeLink, Clock]:
    hw = LoopbackDriver(DriverOptions(count=n, agent_type="infantry"))
    link = FakeLink()
    clock = Clock(100.0)
    p = AgentProcess(hw, link, watchdog=1.0, clock=clock, wall=lambda: NOW)  # type: ignore[arg-type]
    return p, link, clock


def _snap(version: int, members: list[str], of: str = "infantry") -> HierarchySnapshot:
    root = {
        "type": "Squad",
        "path": "0",
        "groups": [
            {"index": 0, "of": of, "kind": "agent", "min": 0, "pref": 1, "max": 8,
             "members": members},
        ],
    }  # fmt: skip
    return HierarchySnapshot(version, root, {of: len(members)}, {})


def _role(aid: str, version: int, index: int = 0, group: int = 0) -> Role:
    return Role(aid, "infantry", version, "0", group, index, "Squad@0")


def test_a_forged_command_at_max_seq_does_not_lock_the_robot() -> None:
    p, _, _ = _proc(1)
    host_seq = int(NOW * 1e6)  # the host numbers commands by its clock in microseconds
    assert p.offer(0, Command(host_seq, "Wander", issued_by="host"))
    assert not p.offer(0, Command(MAX_SEQ, "Stop", issued_by="forger"))
    assert p.stats["seq_ahead"] == 1 and p.counter.counts()[("cmd", "ahead")] == 1
    p.apply_pending()
    # the host's next command still applies: nothing above it was accepted
    assert p.offer(0, Command(host_seq + 1, "Wander", issued_by="host"))
    p.apply_pending()
    assert int(p.applied_seq[0]) == host_seq + 1


def test_a_role_that_contradicts_the_snapshot_is_refused_and_feeds_no_watchdog() -> None:
    p, link, clock = _proc(2)
    a, b = p.ids
    link.hierarchy.put(_snap(3, [a, b]))
    link.roles.put(a, _role(a, 3, index=1))  # forged: the snapshot puts a at index 0
    p.service()
    assert a not in p.roles and p.stats["roles_refused"] == 1
    assert p.counter.counts()[("role", "mismatch")] == 1
    assert p.last_host is None  # the watchdog was not fed
    link.roles.put(a, _role(a, 3, index=0))
    link.roles.put(b, _role(b, 3, index=1))
    p.service()
    assert p.roles[a].index == 0 and p.roles[b].index == 1 and p.last_host == clock.t


def test_a_role_naming_a_snapshot_not_yet_received_waits_for_it() -> None:
    p, link, _ = _proc(1)
    (a,) = p.ids
    link.roles.put(a, _role(a, 4))
    p.service()
    assert a not in p.roles and p.counter.total == 0  # pending, not refused
    link.hierarchy.put(_snap(4, [a]))
    p.service()
    assert p.roles[a].hierarchy_version == 4


def test_a_snapshot_that_misplaces_this_robot_is_refused_and_the_last_one_kept() -> None:
    p, link, _ = _proc(1)
    (a,) = p.ids
    link.hierarchy.put(_snap(1, [a]))
    assert p._hierarchy() is not None
    good = p._view
    link.hierarchy.put(_snap(2, [a], of="excavator"))  # a forged tree: a robot in another type
    assert p._hierarchy() is good and p.stats["hierarchy_refused"] == 1
    bad_counts = HierarchySnapshot(3, _snap(3, [a]).root, {"infantry": 9}, {})
    link.hierarchy.put(bad_counts)
    assert p._hierarchy() is good and p.stats["hierarchy_refused"] == 2
    # the host re-publishes its snapshot every heartbeat: an equal one is not rebuilt
    link.hierarchy.put(_snap(1, [a]))
    assert p._hierarchy() is good


def test_a_host_tick_with_seqs_ahead_of_the_clock_is_refused() -> None:
    p, link, _ = _proc(1)
    (a,) = p.ids
    link.host_tick.put(HostTick(5, NOW, {a: MAX_SEQ}))
    p.service()
    assert p._host_tick is None and p.stats["host_ticks_refused"] == 1 and p.last_host is None
    link.host_tick.put(HostTick(6, NOW, {a: int(NOW * 1e6)}))
    p.service()
    assert p._host_tick is not None and p._host_tick.tick == 6
    # accepted, it feeds the watchdog of robots with a slot only (issue 16 item 10): none here
    assert p.last_host is None


class _FakeSession:
    def declare_subscriber(self, *a: Any, **k: Any) -> Any:
        return self

    def declare_publisher(self, *a: Any, **k: Any) -> Any:
        return self

    def undeclare(self) -> None:
        pass


class _Sample:
    kind = zenoh.SampleKind.PUT

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self.payload = key, payload


def test_other_agents_states_are_kept_only_for_known_ids_and_bounded() -> None:
    link = AgentLink(
        _FakeSession(),  # type: ignore[arg-type]
        "f",
        [("me", "infantry")],
        lockstep=False,
        counter=RejectCounter(),
    )
    link.want_state = {"peer"}.__contains__
    for i in range(3000):  # forged ids: 4,000 of them cost +65 MiB per process before
        aid = f"ghost{i}"
        link._on_state(
            _Sample(keys.agent_state_key("f", aid), AgentState(aid, "infantry", 1, 0.0).to_wire())
        )
    link._on_state(
        _Sample(keys.agent_state_key("f", "peer"), AgentState("peer", "infantry", 1, 0.0).to_wire())
    )
    assert len(link.states) == 1 and link.states.get("peer") is not None
    # and without a filter, the map is still bounded
    link.want_state = None
    for i in range(MAX_PEER_STATES + 50):
        aid = f"g{i}"
        link.states.put(aid, AgentState(aid, "infantry", 1, 0.0))
    assert len(link.states) == MAX_PEER_STATES and link.states.evicted >= 51


def _patrol(t: float) -> dict[str, Any]:
    from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec
    from swarm_agent.training import fit_hfa

    h = HFA("Patrol", states=(StateSpec("start"), StateSpec("go", "Wander")),
            features=(FeatureSpec("t", "@time"),))  # fmt: skip
    return fit_hfa(h.with_samples([Sample(0, 1, (t,)), Sample(1, 1, (t,), True)])).to_dict()


def test_a_library_version_the_host_did_not_issue_lasts_one_heartbeat() -> None:
    from swarm_agent.wire.messages import LibraryEntry

    p, link, _ = _proc(1)
    (a,) = p.ids
    real = LibraryEntry.create("Patrol", 3, "hfa", _patrol(1.0))
    assert p.add_library_entry(real)
    issued = {"Patrol": (3, real.sha256)}
    snap = HierarchySnapshot(1, _snap(1, [a]).root, {"infantry": 1}, {}, issued)
    link.hierarchy.put(snap)
    p.service()
    assert p.library.entry("Patrol").version == 3 and p.stats["library_rolled_back"] == 0
    # a forged entry with a huge version (it replaced the behavior for good before)
    forged = LibraryEntry.create("Patrol", 2**31 - 1, "hfa", _patrol(9.0))
    assert p.add_library_entry(forged)
    assert p.library.entry("Patrol").version == 2**31 - 1
    # the host's next heartbeat re-publishes the same snapshot: the forged version goes
    link.hierarchy.put(HierarchySnapshot(1, snap.root, {"infantry": 1}, {}, issued))
    p.service()
    assert p.library.entry("Patrol").version == 3
    assert p.library.entry("Patrol").sha256 == real.sha256
    assert p.stats["library_rolled_back"] == 1
    assert p.counter.counts()[("library", "not_issued")] == 1
    # a forged entry reusing the host's next version number goes the same way
    assert p.add_library_entry(LibraryEntry.create("Patrol", 4, "hfa", _patrol(7.0)))
    link.hierarchy.put(HierarchySnapshot(1, snap.root, {"infantry": 1}, {}, issued))
    p.service()
    assert p.library.entry("Patrol").version == 3
    # while the host's own new version (listed by its next snapshot) stays
    mine = LibraryEntry.create("Patrol", 4, "hfa", _patrol(2.0))
    assert p.add_library_entry(mine)
    link.hierarchy.put(
        HierarchySnapshot(1, snap.root, {"infantry": 1}, {}, {"Patrol": (4, mine.sha256)})
    )
    p.service()
    assert p.library.entry("Patrol").version == 4 and p.stats["library_rolled_back"] == 2


def test_another_tree_under_the_running_version_needs_two_arrivals() -> None:
    """A one-shot forged snapshot with the running version is held; the host's heartbeat
    (or a restarted host's first snapshot, sent every heartbeat) arrives again and is taken."""
    p, link, _ = _proc(2)
    a, b = p.ids
    link.hierarchy.put(_snap(1, [a, b]))
    first = p._hierarchy()
    assert first is not None
    link.hierarchy.put(_snap(1, [b]))  # same version, another tree
    assert p._hierarchy() is first and p.stats["hierarchy_held"] == 1
    link.hierarchy.put(_snap(1, [a, b]))  # the host's heartbeat: nothing changes
    assert p._hierarchy() is first
    link.hierarchy.put(_snap(1, [b]))
    assert p._hierarchy() is first and p.stats["hierarchy_held"] == 2
    link.hierarchy.put(_snap(1, [b]))  # twice in a row (a restarted host): taken
    view = p._hierarchy()
    assert view is not first and view is not None and a not in view


def test_a_forged_library_index_alone_drops_nothing() -> None:
    from swarm_agent.wire.messages import LibraryEntry

    p, link, _ = _proc(1)
    (a,) = p.ids
    real = LibraryEntry.create("Patrol", 3, "hfa", _patrol(1.0))
    assert p.add_library_entry(real)
    root = _snap(1, [a]).root
    issued = {"Patrol": (3, real.sha256)}
    for lib in (issued, issued, {"Patrol": (1, "0" * 64)}, issued, {}, issued):
        link.hierarchy.put(HierarchySnapshot(1, root, {"infantry": 1}, {}, lib))
        p.service()
    assert p.library.entry("Patrol").version == 3 and p.stats["library_rolled_back"] == 0


def test_roles_of_a_held_tree_wait_with_it_instead_of_being_refused() -> None:
    """A restarted host's first snapshot may reuse the running version with another tree: its
    roles wait for its second arrival rather than count as forged."""
    p, link, _ = _proc(2)
    a, b = p.ids
    link.hierarchy.put(_snap(1, [a, b]))
    link.roles.put(a, _role(a, 1, index=0))
    p.service()
    assert p.roles[a].index == 0
    link.hierarchy.put(_snap(1, [b, a]))  # the new host placed a second
    link.roles.put(a, _role(a, 1, index=1))
    p.service()
    assert p.roles[a].index == 0 and p.counter.total == 0  # held, pending: nothing refused
    link.hierarchy.put(_snap(1, [b, a]))  # its heartbeat
    p.service()
    assert p.roles[a].index == 1 and p.counter.total == 0
