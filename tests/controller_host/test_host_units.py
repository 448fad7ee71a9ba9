"""Host pieces without a network: roster debounce, sticky rescale, feature lookup, command seq."""

from __future__ import annotations

import numpy as np
import pytest

from controller_host.demo_library import _spot_far, build_demo_library, squad_spec
from controller_host.net_subordinates import FeatureTable, NetHierarchy, NetSubordinates, SeqCounter
from controller_host.roster import Roster, RosterChange
from swarm_agent.exports import feature_key, sub_feature
from swarm_agent.hfa import FeatureSpec
from swarm_agent.targets import hier
from swarm_agent.wire import AgentState, Command, HierarchySnapshot, Role
from swarm_agent.wire.messages import MAX_SEQ


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _key(t: str, i: str, fleet: str = "f") -> str:
    return f"swarm/{fleet}/alive/{t}/{i}"


def _join(r: Roster, atype: str, aid: str) -> None:
    """A real agent: its token, then its first state."""
    r.apply(_key(atype, aid), True)
    assert r.heard(aid, atype)


def test_roster_debounces_a_burst_into_one_change() -> None:
    clk = Clock()
    r = Roster("f", debounce=0.5, clock=clk)
    for k in range(5):
        _join(r, "infantry", f"infantry-{k}")
        clk.t += 0.2
        assert r.poll() is None  # still arriving
    clk.t += 0.5
    ch = r.poll()
    assert ch is not None and len(ch.members) == 5 and len(ch.joined) == 5
    assert r.poll() is None  # nothing new


def test_roster_flap_within_window_is_no_change_and_odd_keys_are_counted() -> None:
    clk = Clock()
    r = Roster("f", debounce=0.5, clock=clk)
    _join(r, "spotter", "spotter-0")
    clk.t += 1
    assert r.poll() is not None
    r.apply(_key("spotter", "spotter-0"), False)
    _join(r, "spotter", "spotter-0")
    clk.t += 1
    assert r.poll() is None
    for bad in (
        "swarm/f/alive/Bad Type/x",
        "swarm/other/alive/spotter/s",
        "junk",
        "swarm/f/alive/a",
    ):
        assert not r.apply(bad, True)
    assert not r.apply(_key("shield", "spotter-0"), True)  # one id, two types
    assert r.rejects.total == 5
    assert r.live == {"spotter-0": "spotter"}


def test_roster_max_delay_bounds_a_trickle() -> None:
    clk = Clock()
    r = Roster("f", debounce=0.5, max_delay=1.0, clock=clk)
    out = None
    for k in range(10):
        _join(r, "infantry", f"infantry-{k}")
        clk.t += 0.3
        out = out or r.poll()
    assert out is not None and 0 < len(out.members) < 10


def test_tokens_without_states_never_join_and_pending_ids_are_bounded() -> None:
    """Issue 16 item 5: forged liveliness tokens (anyone can declare one) are only pending; an
    agent joins with its token and a state of the token's type; pending ids are bounded."""
    clk = Clock()
    r = Roster("f", debounce=0.5, max_pending=100, clock=clk)
    for k in range(2000):
        assert r.apply(_key("infantry", f"ghost-{k}"), True)
    clk.t += 1
    assert r.poll() is None and r.live == {}
    assert len(r.pending) == 100 and r.evicted == 1900
    assert r.rejects.by_kind() == {"alive": 1900}
    assert not r.heard("stranger-0", "infantry")  # a state without a token admits nobody
    assert not r.heard("ghost-1999", "spotter")  # nor one of another type than its token
    assert r.heard("ghost-1999", "infantry")
    clk.t += 1
    ch = r.poll()
    assert ch is not None and dict(ch.members) == {"ghost-1999": "infantry"}
    assert len(r.pending) == 99


def test_a_member_whose_states_stop_leaves_at_once_and_comes_back_with_them() -> None:
    """Issue 16 item 9: a hung agent (SIGSTOP, a silent link) keeps its token until the lease
    ends; its state age drops it while the others' states keep coming."""
    clk = Clock()
    r = Roster("f", debounce=0.5, stale_after=1.0, clock=clk)
    for aid in ("a-0", "a-1", "a-2"):
        _join(r, "infantry", aid)
    for _ in range(10):  # everyone publishes at 10 Hz
        clk.t += 0.1
        for aid in ("a-0", "a-1", "a-2"):
            r.heard(aid, "infantry")
    assert r.poll() is not None
    for _ in range(9):  # a-2 hangs; the others publish at 10 Hz
        clk.t += 0.1
        r.heard("a-0", "infantry")
        r.heard("a-1", "infantry")
        assert r.check_stale() == [] and r.poll() is None
    clk.t += 0.15
    r.heard("a-0", "infantry")
    r.heard("a-1", "infantry")
    assert r.check_stale() == ["a-2"]
    ch = r.poll()  # at once, not after the debounce
    assert ch is not None and ch.left == ("a-2",) and r.stale_drops == 1
    assert r.pending == {"a-2": "infantry"}  # its token is still there
    clk.t += 5  # everyone silent (a paused world): nobody is dropped by state age
    assert r.check_stale() == [] and set(r.live) == {"a-0", "a-1"}
    r.heard("a-0", "infantry")  # a-0 publishes again, a-1 still does not: now it is stale
    assert r.check_stale() == ["a-1"]
    r.heard("a-1", "infantry")
    assert set(r.live) == {"a-0", "a-1"}
    assert r.heard("a-2", "infantry")  # it resumed
    clk.t += 0.6
    ch = r.poll()
    assert ch is not None and ch.joined == ("a-2",)


def test_members_that_stop_a_tick_apart_are_not_dropped_when_all_go_silent() -> None:
    """A finished run (or a paused lockstep world): every agent stops, one a tick before the
    others; nobody published after it for a whole stale_after, so nobody is stale."""
    clk = Clock()
    r = Roster("f", debounce=0.0, stale_after=1.0, clock=clk)
    for aid in ("a-0", "a-1"):
        _join(r, "infantry", aid)
    r.poll()
    clk.t += 0.1
    r.heard("a-1", "infantry")  # a-0's last state was a tick earlier
    for _ in range(50):
        clk.t += 0.1
        assert r.check_stale() == []
    assert set(r.live) == {"a-0", "a-1"}


def test_ids_by_type_sorts_naturally() -> None:
    ch = RosterChange({f"infantry-{k}": "infantry" for k in (10, 2, 1)}, (), ())
    assert ch.ids_by_type() == {"infantry": ["infantry-1", "infantry-2", "infantry-10"]}


def _squad(n_inf: int, gone: tuple[str, ...] = ()) -> RosterChange:
    m = {"excavator-0": "excavator", "spotter-0": "spotter"}
    m.update({f"infantry-{k}": "infantry" for k in range(n_inf)})
    for g in gone:
        m.pop(g)
    return RosterChange(m, (), ())


def _members(nh: NetHierarchy) -> list[str]:
    snap = HierarchySnapshot.from_wire(nh.snapshot_wire)
    assert snap.root is not None
    return list(snap.root["groups"][1]["members"])


def test_rescale_keeps_agents_in_place_and_readmits_to_the_old_slot() -> None:
    spec = squad_spec()
    nh = NetHierarchy(spec, build_demo_library(spec), root_behavior="SquadControl")
    nh.rescale(_squad(4), {})
    assert _members(nh) == ["infantry-0", "infantry-1", "infantry-2", "infantry-3"]
    nh.rescale(_squad(4, gone=("infantry-1",)), {})
    assert _members(nh) == ["infantry-0", "infantry-2", "infantry-3"]  # nobody else moved
    nh.rescale(_squad(4), {})
    assert set(_members(nh)) == {"infantry-0", "infantry-1", "infantry-2", "infantry-3"}
    roles = {a: Role.from_wire(b) for a, b in nh.roles().items()}
    assert roles["infantry-1"].controller == "Squad@0" and roles["infantry-1"].group == 1
    assert roles["infantry-1"].hierarchy_version == 3
    # the first tick leaves Start for SquadSearch: every member gets its behavior, once
    assert nh.take_commands() == []
    nh.step(1)
    sent = {a: c.behavior for a, c in nh.take_commands()}
    assert sent["spotter-0"] == "Wander" and sent["infantry-1"] == "Approach"
    nh.step(2)
    assert nh.take_commands() == []


def test_too_few_agents_gives_no_hierarchy_and_unallocated_roles() -> None:
    spec = squad_spec()
    nh = NetHierarchy(spec, build_demo_library(spec))
    nh.rescale(RosterChange({"infantry-0": "infantry", "robot-9": "seeker"}, (), ()), {})
    snap = HierarchySnapshot.from_wire(nh.snapshot_wire)
    assert snap.root is None and snap.unallocated == {"infantry": 1, "seeker": 1}
    assert not Role.from_wire(nh.roles()["infantry-0"]).allocated


def _state(aid: str, **features: float) -> AgentState:
    return AgentState(aid, "spotter", 3, 0.0, ("Wander", "start"), {"done": aid == "b"}, features)


def test_network_subordinates_feature_lookup_flags_behavior_and_missing() -> None:
    table = FeatureTable(["a", "b", "c"])
    spec = sub_feature(_spot_far(2))
    key = feature_key(spec)
    table.update(_state("a", **{key: 10.0}))
    table.update(_state("b", **{key: 30.0}))
    assert not table.update(_state("zz"))  # not ours
    subs = NetSubordinates(table, lambda a, c: None, SeqCounter(0), {})
    np.testing.assert_allclose(subs.feature(np.array([0, 1, 2]), spec), [10.0, 30.0, 0.0])
    assert subs.missing == 1  # c has not published it
    table.update(_state("c", **{key: 7.0}))  # a column, once built, follows new states
    np.testing.assert_allclose(subs.feature(np.array([2, 0]), spec), [7.0, 10.0])
    np.testing.assert_allclose(subs.feature(np.array([0, 1]), FeatureSpec("_", "@done")), [0, 1])
    beh = FeatureSpec("_", "@behavior", args=(("behavior", "Wander"),))
    np.testing.assert_allclose(subs.feature(np.array([0, 2]), beh), [1.0, 1.0])


def test_command_seq_rises_per_agent_and_never_follows_what_agents_report() -> None:
    sent: list[tuple[str, Command]] = []
    table = FeatureTable(["a", "b"])
    seqs = SeqCounter(base=1000)
    subs = NetSubordinates(table, lambda a, c: sent.append((a, c)), seqs, {"a": "Squad@0"})
    subs.command(np.array([0, 1]), "Wander", {})
    subs.command(np.array([0]), "Approach", {"target": hier(0, "0[*]")})
    assert [(a, c.seq) for a, c in sent] == [("a", 1001), ("b", 1001), ("a", 1002)]
    assert sent[0][1].issued_by == "Squad@0" and sent[1][1].issued_by == "host"
    assert sent[2][1].bindings["target"]["subpath"] == "0[*]"
    # a state reporting a higher seq (forged: anyone may put on a state key) changes nothing:
    # the host's numbers come from its clock only (issue 16 item 18)
    table.update(AgentState("b", "spotter", 1, 0.0, cmd_seq=MAX_SEQ - 1))
    subs.command(np.array([1]), "Stop", {})
    assert sent[-1][1].seq == 1002
    assert SeqCounter().base > SeqCounter(base=0).base  # restarts start above earlier numbers


def test_command_seqs_follow_the_clock_across_a_restart() -> None:
    now = [1000.0]
    first = SeqCounter(clock=lambda: now[0])
    a = [first.next("a") for _ in range(5)]
    assert a == sorted(a) and len(set(a)) == 5
    now[0] += 0.5  # the host restarts half a second later: its numbers start above the old ones
    assert SeqCounter(clock=lambda: now[0]).next("a") > a[-1]


def test_bindings_with_arguments_are_sent_and_unsendable_ones_counted() -> None:
    from swarm_agent.targets import ground

    sent: list[tuple[str, Command]] = []
    subs = NetSubordinates(FeatureTable(["a"]), lambda a, c: sent.append((a, c)), SeqCounter(), {})
    subs.command(np.array([0]), "GoTo", {"target": ground("ClosestAgent", type="excavator")})
    assert sent[0][1].bindings["target"]["args"] == {"type": "excavator"}
    subs.command(np.array([0]), "GoTo", {"target": ground("ClosestAgent", type="x" * 300)})
    assert len(sent) == 1 and subs.unsendable == 1


def test_lockstep_gate_waits_for_every_agent_or_times_out() -> None:
    spec = squad_spec()
    nh = NetHierarchy(spec, build_demo_library(spec), lockstep_timeout=1.0)
    nh.rescale(_squad(1), {})
    ids = nh.table.ids
    for a in ids[:-1]:
        nh.update_states([AgentState(a, "infantry", 1, 0.0)])
    assert nh.lockstep_ready(10.0) is None
    nh.update_states([AgentState(ids[-1], "infantry", 1, 0.0)])
    assert nh.lockstep_ready(10.1) == 1
    nh.step(1)
    nh.update_states([AgentState(ids[0], "infantry", 2, 0.0)])
    assert nh.lockstep_ready(20.0) is None
    assert nh.lockstep_ready(21.5) == 2 and nh.lockstep_timeouts == 1


def test_lockstep_first_tick_waits_for_the_whole_fleet() -> None:
    """A roster that settled on part of the fleet (one agent process was late) does not step
    tick 0 while ``wait_agents`` are not in it; once they are, it does, and later ticks never
    wait on the count (an agent that leaves mid-run does not stop the fleet)."""
    spec = squad_spec()
    nh = NetHierarchy(spec, build_demo_library(spec), lockstep_timeout=1.0, wait_agents=4)
    nh.rescale(_squad(1), {})  # 3 of the 4
    for a in nh.table.ids:
        nh.update_states([AgentState(a, "infantry", 0, 0.0)])
    assert nh.lockstep_ready(10.0) is None
    assert nh.lockstep_ready(30.0) is None  # not the lockstep timeout: the fleet is not there
    nh.rescale(_squad(2), {})
    for a in nh.table.ids:
        nh.update_states([AgentState(a, "infantry", 0, 0.0)])
    assert nh.lockstep_ready(31.0) == 0
    nh.step(0)
    nh.rescale(_squad(1), {})  # one left
    for a in nh.table.ids:
        nh.update_states([AgentState(a, "infantry", 1, 0.0)])
    assert nh.lockstep_ready(32.0) == 1
    with pytest.raises(ValueError, match="wait_agents"):
        NetHierarchy(spec, build_demo_library(spec), wait_agents=-1)


@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_host_config_rejects_bad_rate(bad: float) -> None:
    from controller_host.host import HostConfig

    with pytest.raises(ValueError, match="rate"):
        HostConfig("f", squad_spec(), None, rate=bad)


def test_the_seq_counter_never_leaves_the_wire_range() -> None:
    from swarm_agent.wire.messages import MAX_SEQ

    seqs = SeqCounter(base=MAX_SEQ - 2)
    for _ in range(4):
        seq = seqs.next("a")
        assert 0 <= seq <= MAX_SEQ
        Command(seq, "Stop").to_wire()  # still sendable
    assert seqs.saturated == 2
    assert SeqCounter().base < MAX_SEQ // 4  # a microsecond clock: two centuries of headroom


class _Query:
    """A query the host answers: what it replies and whether it let it go."""

    def __init__(self, key: str) -> None:
        import zenoh

        self.key_expr = zenoh.KeyExpr(key)
        self.replies: list[str] = []
        self.dropped = False

    def reply(self, key: str, payload: bytes) -> None:
        self.replies.append(key)

    def drop(self) -> None:
        self.dropped = True


class _QuerySession:
    def __init__(self) -> None:
        self.handlers: dict[str, object] = {}

    def declare_queryable(self, key: str, handler: object) -> object:
        self.handlers[key] = handler
        return object()


def test_a_query_flood_drops_the_oldest_queries_and_counts_them(tmp_path) -> None:
    from controller_host.demo_library import seed_library
    from controller_host.host import QUERY_BACKLOG, HostConfig, HostProcess, host_stats_key

    spec = squad_spec()
    seed_library(tmp_path / "lib", spec)
    fs = _QuerySession()
    host = HostProcess(HostConfig("f", spec, tmp_path / "lib"), fs)  # type: ignore[arg-type]
    key = host_stats_key("f")
    host._declare_queryable("stats", key)
    flood = [_Query(key) for _ in range(QUERY_BACKLOG + 300)]
    for q in flood:
        fs.handlers[key](q)  # type: ignore[operator]
    host._serve_queries()
    answered = [q for q in flood if q.replies]
    assert answered == flood[300:]  # the newest ones, each answered once and let go
    assert all(q.dropped and q.replies == [key] for q in answered)
    st = host.stats()
    assert st["queries"] == QUERY_BACKLOG and st["queries_dropped"] == 300
