"""The host against well-formed hostile input (issue 16 items 4, 14, 17, 18): per-id state
bounded, its loop surviving what a step raises, the snapshot re-published every heartbeat,
training sessions that cannot pile up or leave a robot in a trainer's last command."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import zenoh

from swarm_agent.training import _Overlay
from swarm_agent.wire import AgentState, HierarchySnapshot
from swarm_agent.wire.messages import MAX_SEQ
from tests.controller_host.test_training_service import EXC, _draft, _feed, _host, _train


class _Sample:
    kind = zenoh.SampleKind.PUT

    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self.payload = key, payload


def test_states_of_ids_without_a_live_token_cost_nothing_and_are_counted(tmp_path: Path) -> None:
    host, _ = _host(tmp_path)
    for i in range(4000):  # 4,000 forged ids cost +65-73 MiB in the host before
        aid = f"ghost{i}"
        host._on_state(
            _Sample(f"swarm/f/agent/{aid}/state", AgentState(aid, "infantry", 1, 0.0).to_wire())
        )
    host._on_state(
        _Sample(
            "swarm/f/agent/infantry-0/state", AgentState("infantry-0", "infantry", 1, 0.0).to_wire()
        )
    )
    assert len(host.states) == 1 and host.states.get("infantry-0") is not None
    assert host.rejects.counts()[("state", "unknown_agent")] == 4000


def test_a_state_right_after_its_token_is_taken_before_the_loop_applies_the_token(
    tmp_path: Path,
) -> None:
    host, _ = _host(tmp_path)
    host._on_alive(_Sample("swarm/f/alive/infantry/newbie-0", b""))  # not applied yet
    st = AgentState("newbie-0", "infantry", 1, 0.0)
    host._on_state(_Sample("swarm/f/agent/newbie-0/state", st.to_wire()))
    assert host.states.get("newbie-0") is not None  # decoded, kept for the roster
    assert ("state", "unknown_agent") not in host.rejects.counts()  # a race is no attack
    gone = _Sample("swarm/f/alive/infantry/newbie-0", b"")
    gone.kind = zenoh.SampleKind.DELETE  # type: ignore[misc]
    host._on_alive(gone)
    host._on_state(_Sample("swarm/f/agent/newbie-0/state", st.to_wire()))
    assert host.rejects.counts()[("state", "unknown_agent")] == 1  # once the token is gone


def test_a_forged_state_does_not_move_the_hosts_command_seqs(tmp_path: Path) -> None:
    host, fs = _host(tmp_path)
    host.states.put("infantry-0", AgentState("infantry-0", "infantry", 1, 0.0, cmd_seq=MAX_SEQ))
    host.poll_once()
    host.tick(1)  # SquadSearch commands the infantry
    seqs = [c.seq for c in fs.commands("infantry-0")]
    assert seqs and all(s < MAX_SEQ // 2 for s in seqs)  # the host's clock, not the report


def test_the_host_loop_counts_a_failing_step_and_goes_on(tmp_path: Path) -> None:
    host, _ = _host(tmp_path)
    stop = threading.Event()
    calls = {"poll": 0, "step": 0}
    real_poll = host.poll_once

    def poll() -> None:
        calls["poll"] += 1
        real_poll()
        if calls["step"] >= 3:
            stop.set()

    def step(t: int) -> None:
        calls["step"] += 1
        raise OverflowError("Python int too large to convert to C long")

    host.poll_once = poll  # type: ignore[method-assign]
    host.hs.step = step  # type: ignore[method-assign]
    host.run(stop)  # before: the first OverflowError ended the host
    assert calls["step"] >= 3
    assert host.counters["loop_errors"] >= 3
    assert host.rejects.counts()[("host", "error")] >= 3


def test_the_heartbeat_republishes_the_hierarchy_snapshot(tmp_path: Path) -> None:
    host, fs = _host(tmp_path)
    fs.out.clear()
    host.heartbeat()
    snaps = [HierarchySnapshot.from_wire(p) for k, p in fs.out if k == "swarm/f/hierarchy"]
    assert len(snaps) == 1 and snaps[0].version == host.hs.version and snaps[0].root is not None
    assert any(k.endswith("/role") for k, _ in fs.out)


def test_a_thousand_sessions_do_not_nest_the_library(tmp_path: Path) -> None:
    """~1,000 sessions killed the host with a RecursionError (each wrapped the library)."""
    host, _ = _host(tmp_path, max_training_sessions=2)
    runner = host.hs.runtime.controller_runners["Squad"]  # type: ignore[union-attr]
    draft: dict[str, Any] = dict(
        _draft().to_dict(), name="SquadDraft", agent_type="*", params=[], features=[]
    )
    draft["states"] = [{"name": "start"}, {"name": "go", "behavior": "SquadSearch"}]
    for i in range(1000):
        sid = f"s{i}"
        rep = _train(host, sid, "start", controller="Squad@0", behavior=draft)
        assert rep.ok, rep.error
        assert _train(host, sid, "stop").ok
    lib = runner.library
    assert not isinstance(lib, _Overlay) or not isinstance(lib.base, _Overlay)
    assert host.training.active() == [] and host.training._event_seq == {}
    assert host.training._last_op == {}


def test_an_idle_session_is_stopped_and_its_robot_handed_back(tmp_path: Path) -> None:
    host, fs = _host(tmp_path, training_idle_timeout=60.0)
    now = [1000.0]
    host.training.clock = lambda: now[0]
    host.tick(1)
    rep = _train(host, "s1", "start", agent="infantry-0", behavior=_draft().to_dict(),
                 bindings={"target": EXC})  # fmt: skip
    assert rep.ok, rep.error
    _feed(host, "infantry-0", 2)
    assert fs.commands("infantry-0")[-1].issued_by == "trainer:s1"
    now[0] += 30.0
    host.heartbeat()
    assert host.training.active() == ["s1"]  # not idle long enough
    now[0] += 61.0  # the trainer went away
    host.heartbeat()
    assert host.training.active() == [] and host.training.expired == 1
    back = fs.commands("infantry-0")[-1]
    assert back.issued_by == "Squad@0"  # its controller commands it again, not the trainer
    assert host.stats()["training_expired"] == 1


def test_the_published_snapshot_lists_the_library_the_host_issued(tmp_path: Path) -> None:
    host, fs = _host(tmp_path)
    fs.out.clear()
    host.heartbeat()
    (snap,) = [HierarchySnapshot.from_wire(p) for k, p in fs.out if k == "swarm/f/hierarchy"]
    assert snap.library == {e.name: (e.version, e.sha256) for e in host.library.entries()}
    assert "SquadControl" in snap.library


def test_an_agent_that_leaves_takes_its_publishers_and_state_with_it(tmp_path: Path) -> None:
    host, _ = _host(tmp_path)
    host.heartbeat()  # role publishers for every roster agent
    assert "swarm/f/agent/spotter-0/role" in host._pubs
    host.states.put("spotter-0", AgentState("spotter-0", "spotter", 1, 0.0))
    host.roster.apply("swarm/f/alive/spotter/spotter-0", False)
    host._rescale(host.roster.settle_now())
    assert not any("spotter-0" in k for k in host._pubs)  # kept forever before (role key)
    assert host.states.get("spotter-0") is None
