"""The console's fleet model: coalesced deltas, hostile payloads counted, never stored."""

from __future__ import annotations

import msgpack
import pytest

from controller_host.console.model import FleetModel, hierarchy_members
from swarm_agent.wire import AgentState, ControllerState, HierarchySnapshot, Snapshot
from swarm_cli.console import ConsoleConfig, is_loopback, parse_http


def _state(aid: str, tick: int, stack: tuple[str, ...] = ("Approach", "go")) -> bytes:
    return AgentState(aid, "infantry", tick, 1000.0 + tick, stack).to_wire()


ROOT = {
    "type": "Squad", "path": "0",
    "groups": [{"index": 0, "of": "infantry", "kind": "agent", "min": 1, "pref": 2, "max": 4,
                "members": ["infantry-0"]}],
}  # fmt: skip


def test_deltas_carry_only_what_changed_and_coalesce_skipped_frames() -> None:
    m = FleetModel("f", "w", clock=lambda: 5000.0)
    m.on_alive("swarm/f/alive/infantry/infantry-0", True)
    m.on_alive("swarm/f/alive/infantry/infantry-1", True)
    m.on_agent_state("swarm/f/agent/infantry-0/state", _state("infantry-0", 1))
    full = m.delta(0)
    assert full["full"] and set(full["robots"]) == {"infantry-0", "infantry-1"}
    assert full["robots"]["infantry-0"]["stack"] == ["Approach", "go"]
    seq = full["seq"]
    assert "robots" not in m.delta(seq)  # nothing new
    # three states of infantry-1 while a slow client sent nothing: one delta, the newest state
    for t in (1, 2, 3):
        m.on_agent_state("swarm/f/agent/infantry-1/state", _state("infantry-1", t))
    d = m.delta(seq)
    assert set(d["robots"]) == {"infantry-1"} and d["robots"]["infantry-1"]["tick"] == 3
    # an older (reordered) state does not overwrite a newer one
    m.on_agent_state("swarm/f/agent/infantry-1/state", _state("infantry-1", 2))
    assert m.robot("infantry-1")["tick"] == 3  # type: ignore[index]
    m.on_hierarchy("swarm/f/hierarchy", HierarchySnapshot(3, ROOT, {"infantry": 1}).to_wire())
    d2 = m.delta(d["seq"])
    assert d2["hierarchy"]["version"] == 3 and set(d2["robots"]) == {"infantry-0"}
    assert m.robot("infantry-0")["controller"] == "Squad@0"  # type: ignore[index]
    m.forget_robot("infantry-1")
    assert m.delta(d2["seq"])["removed"] == {"robots": ["infantry-1"]}


def test_hostile_payloads_are_counted_and_change_nothing() -> None:
    m = FleetModel("f", "w")
    seq = m.delta(0)["seq"]
    m.on_agent_state("swarm/f/agent/infantry-0/state", b"\xc1garbage")
    m.on_agent_state("swarm/f/agent/infantry-0/state", _state("someone-else", 1))  # id mismatch
    m.on_agent_state("swarm/f/agent/bad$id/state", _state("infantry-0", 1))
    m.on_controller_state("swarm/f/controller/Squad~0/state", msgpack.packb({"v": 1}))
    m.on_snapshot("sim/w/snapshot", msgpack.packb({"v": 1, "t": "snapshot", "tick": -1}))
    m.on_hierarchy("swarm/f/hierarchy", msgpack.packb([1, 2, 3]))
    m.on_alive("swarm/f/alive/BadType/x", True)
    m.on_train_event("swarm/f/train/s1/event", b"")
    assert m.rejects.total == 8
    assert m.delta(seq).keys() == {"t", "seq", "now", "full"} and m.robots == {}


def test_snapshot_fills_the_map_and_the_robots_health() -> None:
    m = FleetModel("f", "w")
    m.on_alive("swarm/f/alive/infantry/infantry-0", True)
    snap = Snapshot(
        7, 0.7, ("infantry-0", "archer-0"), ("infantry", "archer"), (1.0, 2.0), (3.0, 4.0),
        (0.0, 0.0), (50.0, 10.0), (("21", 5.0, 6.0, 3.0),), (100.0, 10.0), (0, -1),
        (False, True), (2.5,), 580.0,
    )  # fmt: skip
    m.on_snapshot("sim/w/snapshot", snap.to_wire())
    w = m.delta(0)["world"]
    assert w["map_size"] == 580.0 and w["ore"] == [2.5] and w["robots"]["ids"] == ["infantry-0"]
    assert w["robots"]["health"] == [0.5] and w["archers"]["disabled"] == [True]
    r = m.robot("infantry-0")
    assert r is not None and (r["team"], r["health"], r["max_health"]) == (0, 50.0, 100.0)


def test_controller_states_and_members() -> None:
    m = FleetModel("f")
    cs = ControllerState("Squad@0", "Squad", 4, 1.0, ("SquadControl", "search"), {"far": 3.0})
    m.on_controller_state("swarm/f/controller/Squad~0/state", cs.to_wire())
    assert m.controller("Squad@0")["features"] == {"far": 3.0}  # type: ignore[index]
    assert hierarchy_members(ROOT) == {"infantry-0": ("Squad@0", 0)}
    # a hierarchy without that controller drops it
    m.on_hierarchy("swarm/f/hierarchy", HierarchySnapshot(2, None).to_wire())
    assert m.controller("Squad@0") is None


def test_console_config_needs_a_token_off_loopback() -> None:
    assert parse_http("127.0.0.1:0") == ("127.0.0.1", 0) and parse_http("[::1]:80") == ("::1", 80)
    assert is_loopback("localhost") and is_loopback("127.0.0.2") and not is_loopback("0.0.0.0")
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_http("8080")
    with pytest.raises(ValueError, match="token is required"):
        ConsoleConfig(fleet="f", host="0.0.0.0")
    ConsoleConfig(fleet="f", host="0.0.0.0", token="long-enough-token")
