"""AgentProcess without a network: commands, latest-wins, watchdog, states; driver loading."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_agent.agent_link import bindings_from_wire, bindings_to_wire
from swarm_agent.agent_process import AgentProcess
from swarm_agent.drivers import DriverError, DriverOptions, LoopbackDriver, load_driver
from swarm_agent.errors import TargetError
from swarm_agent.hfa import HFA, FeatureSpec, Sample, StateSpec
from swarm_agent.targets import ground, hier, param, self_target
from swarm_agent.training import fit_hfa
from swarm_agent.wire.messages import AgentState, Command, LibraryEntry


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _proc(n: int = 2, watchdog: float = 1.0) -> tuple[AgentProcess, LoopbackDriver, FakeClock]:
    hw = LoopbackDriver(DriverOptions(count=n, agent_type="infantry"))
    clock = FakeClock()
    return AgentProcess(hw, watchdog=watchdog, clock=clock), hw, clock


def _tick(p: AgentProcess, hw: LoopbackDriver) -> None:
    frame = hw.read(0.0)
    assert frame is not None
    p.step(frame, threading.Event())


def _cmd(seq: int, behavior: str = "Wander", **kw: object) -> Command:
    return Command(seq, behavior, issued_by="test", **kw)  # type: ignore[arg-type]


def test_commands_apply_at_the_next_tick_and_move_robots() -> None:
    p, hw, _ = _proc()
    start = hw.frame.pos.copy()
    assert p.status(0) == "idle"
    assert p.offer(0, _cmd(1)) and p.offer(1, _cmd(4))
    _tick(p, hw)
    assert p.applied_seq.tolist() == [1, 4]
    assert p.runner.current_behavior(np.arange(2)) == ["Wander", "Wander"]
    for _ in range(5):
        _tick(p, hw)
    assert np.all(np.linalg.norm(hw.frame.pos - start, axis=1) > 3.0)
    assert p.status(0) == "ok" and p.stats["commands_applied"] == 2


def test_stale_and_repeated_sequence_numbers_are_dropped_and_counted() -> None:
    p, hw, _ = _proc(1)
    p.offer(0, _cmd(5))
    _tick(p, hw)
    assert not p.offer(0, _cmd(3, "Stop"))  # older than the applied one
    assert not p.offer(0, _cmd(5, "Stop"))  # the applied one again
    _tick(p, hw)
    assert p.stats["stale_commands"] == 2
    assert p.applied_seq[0] == 5 and p.runner.current_behavior(np.arange(1)) == ["Wander"]


def test_latest_pending_command_wins_and_reordered_older_is_stale() -> None:
    p, hw, _ = _proc(1)
    assert p.offer(0, _cmd(2, "Stop"))
    assert p.offer(0, _cmd(3, "Wander"))  # supersedes 2 before it was applied
    assert not p.offer(0, _cmd(1, "Stop"))  # arrived late: older than the pending one
    _tick(p, hw)
    assert p.applied_seq[0] == 3 and p.runner.current_behavior(np.arange(1)) == ["Wander"]
    assert p.stats["superseded_commands"] == 1 and p.stats["stale_commands"] == 1


def test_a_bad_command_is_counted_and_does_not_stop_the_robot() -> None:
    p, hw, _ = _proc(1)
    p.offer(0, _cmd(1))
    _tick(p, hw)
    p.offer(0, _cmd(2, "NoSuchBehavior"))
    p.offer(0, _cmd(3, "GoTo"))  # its parameter 'target' is not bound
    _tick(p, hw)
    p.offer(0, _cmd(4, "GoTo", bindings={"target": {"kind": "ground", "name": "Nowhere"}}))
    _tick(p, hw)
    assert p.stats["bad_commands"] == 2 and p.stats["superseded_commands"] == 1
    assert p.applied_seq[0] == 1 and p.runner.current_behavior(np.arange(1)) == ["Wander"]


def test_watchdog_stops_robots_and_a_new_command_clears_it() -> None:
    p, hw, clock = _proc(2, watchdog=1.0)
    clock.t += 50.0
    _tick(p, hw)
    assert not p.safe  # the host never spoke: nothing to time out
    p.offer(0, _cmd(1))
    p.offer(1, _cmd(1))
    _tick(p, hw)
    clock.t += 0.9
    _tick(p, hw)
    assert not p.safe
    clock.t += 0.2
    _tick(p, hw)
    assert p.safe and p.status(0) == "safe:watchdog" and p.stats["watchdog_trips"] == 1
    assert p.runner.current_behavior(np.arange(2)) == ["Stop", "Stop"]
    pos = hw.frame.pos.copy()
    _tick(p, hw)
    assert np.array_equal(hw.frame.pos, pos)  # stopped
    p.offer(0, _cmd(2, ttl=30.0))
    # the host commanded robot 0 again: it alone leaves safe mode, robot 1 has no command
    assert p.status(0) != "safe:watchdog" and p.status(1) == "safe:watchdog"
    _tick(p, hw)
    assert p.runner.current_behavior(np.arange(2)) == ["Wander", "Stop"]
    clock.t += 10.0  # within the command's ttl, which overrides --watchdog
    _tick(p, hw)
    assert p.safe_rows.tolist() == [False, True] and p.stats["watchdog_trips"] == 1


def test_state_payloads_decode_under_the_contract() -> None:
    p, hw, _ = _proc(2)
    p.offer(0, _cmd(7))
    _tick(p, hw)
    frame = hw.read(0.0)
    assert frame is not None
    p.runtime.observe(frame)
    states = [AgentState.from_wire(b) for b in p.state_payloads(frame, 1.5)]
    assert [s.id for s in states] == p.ids
    assert states[0].cmd_seq == 7 and states[1].cmd_seq == -1
    assert states[0].stack[0] == "Wander" and states[1].stack == ()
    assert states[0].status == "ok" and states[1].status == "idle"
    assert states[0].pose[:2] == tuple(frame.pos[0])
    assert set(states[0].flags) == {"done", "failed", "safe"}


REFS = st.sampled_from(
    [
        ground("ClosestOre"),
        ground("ClosestAgent", type="infantry", friend=True),
        ground("X", a=1, b=2.5),
        hier(1, "0[*:1[*]]", "centroid"),
        param("A"),
        self_target(),
    ]
)


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.sampled_from(["target", "threat", "A"]), REFS, max_size=3))
def test_bindings_round_trip_through_a_command(bindings: dict) -> None:
    wire = bindings_to_wire(bindings)
    cmd = Command.from_wire(Command(1, "GoTo", wire, "host", 0.0).to_wire())
    assert bindings_from_wire(cmd.bindings) == bindings


def test_bindings_reject_arguments_on_non_ground_targets() -> None:
    with pytest.raises(TargetError, match="unknown field"):
        bindings_from_wire({"t": {"kind": "self", "args": {"x": 1}}})


# -- driver loading ---------------------------------------------------------------------------
def test_loopback_driver_loads_by_entry_point() -> None:
    hw = load_driver("swarm_agent.drivers:LoopbackDriver", DriverOptions(count=3))
    assert [r.id for r in hw.robots()] == ["infantry-0", "infantry-1", "infantry-2"]
    assert hw.robot_ids() == [0, 1, 2]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("nocolon", "expected"),
        ("a:b:c", "expected"),
        (":Cls", "expected"),
        ("no_such_module_xyz:Driver", "cannot import"),
        ("swarm_agent.drivers:NoSuchDriver", "has no"),
        ("swarm_agent.drivers:HARDWARE_MEMBERS", "not a class"),
        ("swarm_agent.drivers:Robot", "cannot build"),
        ("swarm_agent.drivers:DriverOptions", "lacks"),
        ("sim:", "world name"),
    ],
)
def test_bad_hardware_specs_name_the_problem(spec: str, match: str) -> None:
    with pytest.raises(DriverError, match=match):
        load_driver(spec, DriverOptions())


def test_driver_robot_descriptions_are_checked() -> None:
    with pytest.raises(DriverError, match="bad robot description"):
        load_driver("swarm_agent.drivers:LoopbackDriver", DriverOptions(robot_ids=("bad id",)))
    with pytest.raises(DriverError, match="not unique"):
        load_driver("swarm_agent.drivers:LoopbackDriver", DriverOptions(robot_ids=("a", "a")))
    with pytest.raises(ValueError, match="unknown mining object type"):
        load_driver("swarm_agent.drivers:LoopbackDriver", DriverOptions(agent_type="robot"))
    with pytest.raises(DriverError, match="not a number"):
        LoopbackDriver(DriverOptions(args={"speed": "fast"}))


def test_a_trainers_command_makes_the_agent_report_the_drafts_features() -> None:
    from swarm_agent.exports import feature_key
    from swarm_agent.hfa import FeatureSpec
    from swarm_agent.learning.model import FeatureKind

    p, hw, _ = _proc(2)
    spec = FeatureSpec("_sub", "DistanceTo", FeatureKind.CONTINUOUS, (("target", ground("Home")),))
    assert p.offer(0, _cmd(1, "Wander", report=(spec.to_dict(),)))
    assert p.offer(1, _cmd(1, "Wander"))
    for _ in range(5):
        _tick(p, hw)
    feats = p.features()
    key = feature_key(spec)
    assert key in feats[0] and feats[0][key] > 0.0  # it walked away from home
    assert key not in feats[1]  # robot 1's command asked for nothing
    # a command naming a feature the robot does not have is refused, not stepped
    bad = FeatureSpec("_sub", "NoSuchFeature", FeatureKind.CONTINUOUS)
    assert p.offer(0, _cmd(2, "Stop", report=(bad.to_dict(),)))
    _tick(p, hw)
    assert p.stats["bad_commands"] == 1


def _entry(version: int, hfa: object) -> LibraryEntry:
    return LibraryEntry.create("Patrol", version, "hfa", hfa.to_dict())  # type: ignore[attr-defined]


def _patrol(*states: StateSpec) -> object:
    h = HFA("Patrol", states=(StateSpec("start"), *states), features=(FeatureSpec("t", "@time"),))
    return fit_hfa(h.with_samples([Sample(0, len(states), (0.0,)),
                                   Sample(len(states), len(states), (0.0,), True)]))  # fmt: skip


def test_states_report_training_version_and_commander() -> None:
    p, hw, _ = _proc(2)
    assert p.add_library_entry(_entry(1, _patrol(StateSpec("a", "Stop"), StateSpec("b", "Wander"))))
    p.offer(0, Command(1, "Patrol", issued_by="Squad@0"))
    p.offer(1, Command(1, "Wander", issued_by="trainer:les1"))
    _tick(p, hw)
    st = [AgentState.from_wire(b) for b in p.state_payloads(hw.read(0.0), 0.0)]  # type: ignore[arg-type]
    assert (st[0].status, st[0].version, st[0].commander) == ("ok", 1, "Squad@0")
    assert (st[1].status, st[1].version, st[1].commander) == ("training:les1", 0, "trainer:les1")


def test_a_hot_push_with_other_states_moves_robots_and_an_unusable_one_is_refused() -> None:
    p, hw, _ = _proc(1)
    p.add_library_entry(_entry(1, _patrol(StateSpec("a", "Stop"), StateSpec("b", "Wander"))))
    p.offer(0, Command(1, "Patrol", issued_by="Squad@0"))
    for _ in range(3):
        _tick(p, hw)
    assert p.runner.stack(0)[:2] == ["Patrol", "b"]  # the third state
    assert p.add_library_entry(_entry(2, _patrol(StateSpec("only", "Wander"))))
    for _ in range(3):
        _tick(p, hw)  # (was: IndexError in the engine's model lookup, the robot process died)
    assert p.runner.stack(0)[:2] == ["Patrol", "only"] and p.version(0) == 2
    assert p.add_library_entry(_entry(3, _patrol(StateSpec("x", "Fly"))))
    assert p.stats["library_refused"] == 1 and p.counter.by_kind() == {"library": 1}
    _tick(p, hw)
    assert p.runner.stack(0)[:2] == ["Patrol", "only"] and p.version(0) == 2


def test_an_overflow_in_a_step_or_a_read_is_counted_and_the_loop_goes_on() -> None:
    p, hw, _ = _proc(1)
    p.offer(0, _cmd(1))
    real_step, real_read = p.runtime.step, hw.read
    calls = {"step": 0, "read": 0}

    def bad_step() -> object:
        calls["step"] += 1
        if calls["step"] == 1:
            raise OverflowError("Python int too large to convert to C long")
        return real_step()

    p.runtime.step = bad_step  # type: ignore[method-assign]
    _tick(p, hw)  # the step fails: counted, robots stopped, no exception
    assert p.stats["step_errors"] == 1 and p.counter.by_kind() == {"tick": 1}
    stop = threading.Event()

    def bad_read(timeout: float) -> object:
        calls["read"] += 1
        if calls["read"] == 1:
            raise TypeError("a hostile reading")
        if calls["read"] > 4:
            stop.set()
        return real_read(timeout)

    hw.read = bad_read  # type: ignore[method-assign]
    p.run(stop, rate=1000.0)
    assert p.stats["tick_errors"] == 1 and p.stats["ticks"] >= 3
    assert p.counter.total == 2


def test_a_stale_command_neither_feeds_the_watchdog_nor_sets_its_ttl() -> None:
    p, hw, clock = _proc(1, watchdog=1.0)
    assert p.offer(0, _cmd(5, ttl=1.0))
    _tick(p, hw)
    clock.t += 0.8
    assert not p.offer(0, _cmd(3, ttl=1e9))  # a replayed old command with a huge ttl
    assert p.cmd_ttl == 1.0
    clock.t += 0.4  # 1.2 s after the last accepted command
    _tick(p, hw)
    assert p.safe and p.stats["watchdog_trips"] == 1


class _FakeLink:
    """What AgentProcess reads from its AgentLink, without a network."""

    def __init__(self) -> None:
        from swarm_agent.wire.session import FifoInbox, LatestMap, LatestSlot

        self.wake = threading.Event()
        self.commands: FifoInbox = FifoInbox(64)
        self.library: FifoInbox = FifoInbox(64)
        self.roles: LatestMap = LatestMap()
        self.states: LatestMap = LatestMap()
        self.hierarchy: LatestSlot = LatestSlot()
        self.host_tick: LatestSlot = LatestSlot()
        self.want_state = None
        self.published: list[bytes] = []

    def publish_state(self, row: int, data: bytes) -> None:
        self.published.append(data)

    def fetch_library(self, name: str | None, timeout: float = 1.0) -> None:
        pass

    def hierarchy_of(self, version: int, members: list[str]) -> None:
        from swarm_agent.wire.messages import HierarchySnapshot

        root = {"type": "Squad", "path": "0", "groups": [
            {"index": 0, "of": "infantry", "kind": "agent", "min": 0, "pref": 1, "max": 8,
             "members": members}]}  # fmt: skip
        self.hierarchy.put(HierarchySnapshot(version, root, {"infantry": len(members)}, {}))

    def role(self, aid: str, version: int, index: int | None) -> None:
        """The host's Role heartbeat for ``aid`` (``index`` None: unallocated)."""
        from swarm_agent.wire.messages import Role

        if index is None:
            self.roles.put(aid, Role(aid, "infantry", version))
        else:
            self.roles.put(aid, Role(aid, "infantry", version, "0", 0, index, "Squad@0"))


def test_heartbeats_feed_only_robots_with_a_slot_so_a_dissolved_hierarchy_goes_safe() -> None:
    """Issue 16 item 10: the host keeps publishing roles after a robot lost its slot; its role
    says unallocated, its controller is gone and its last command is nobody's: it goes safe
    within the watchdog although the heartbeats keep coming. A robot still in a slot does not."""
    hw = LoopbackDriver(DriverOptions(count=2, agent_type="infantry"))
    clock = FakeClock()
    link = _FakeLink()
    p = AgentProcess(hw, link, watchdog=1.0, clock=clock)  # type: ignore[arg-type]
    a, b = p.ids
    link.hierarchy_of(1, [a, b])
    link.role(a, 1, 0)
    link.role(b, 1, 1)
    assert p.offer(0, _cmd(1)) and p.offer(1, _cmd(1))
    _tick(p, hw)
    link.hierarchy_of(2, [a])  # b is rescaled out
    for _ in range(5):  # 3 s of heartbeats: robot a keeps its slot, robot b lost it
        clock.t += 0.6
        link.role(a, 2, 0)
        link.role(b, 2, None)
        _tick(p, hw)
    assert p.status(0) == "ok" and p.status(1) == "safe:watchdog"
    assert p.runner.current_behavior(np.arange(2)) == ["Wander", "Stop"]
    assert p.stats["watchdog_trips"] == 1
    clock.t += 0.6  # the hierarchy takes b back: its heartbeat feeds it and clears the status
    link.hierarchy_of(3, [a, b])
    link.role(a, 3, 0)
    link.role(b, 3, 1)
    _tick(p, hw)
    assert p.status(1) != "safe:watchdog"
