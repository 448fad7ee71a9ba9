"""The host's training service and host ops without a network: a recording stand-in for the
zenoh session, the demo Squad, robot states fed by hand."""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from controller_host.controllers import controller_library
from controller_host.demo_library import approach_hfa, seed_library, squad_spec
from controller_host.host import HostConfig, HostProcess
from controller_host.net_subordinates import NetHierarchy
from controller_host.roster import RosterChange
from controller_host.training_service import AgentSession
from swarm_agent.hfa import HFA, StateSpec
from swarm_agent.targets import ground
from swarm_agent.wire import AgentState, Command, HostRequest, TrainRequest
from tests.integration.test_trainer import approach2

EXC = ground("ClosestAgent", type="excavator").to_dict()
ROBOTS = {"excavator-0": "excavator", "infantry-0": "infantry", "infantry-1": "infantry",
          "spotter-0": "spotter"}  # fmt: skip


class _Pub:
    def __init__(self, out: list[tuple[str, bytes]], key: str) -> None:
        self.out, self.key = out, key

    def put(self, payload: bytes) -> None:
        self.out.append((self.key, payload))

    def undeclare(self) -> None:
        pass


class FakeSession:
    """Records what the host publishes."""

    def __init__(self) -> None:
        self.out: list[tuple[str, bytes]] = []

    def declare_publisher(self, key: str, **kw: Any) -> _Pub:
        return _Pub(self.out, key)

    def put(self, key: str, payload: bytes, **kw: Any) -> None:
        self.out.append((key, payload))

    def commands(self, aid: str) -> list[Command]:
        return [Command.from_wire(p) for k, p in self.out if k == f"swarm/f/agent/{aid}/cmd"]


def _host(tmp_path: Path, **kw: Any) -> tuple[HostProcess, FakeSession]:
    spec = squad_spec()
    seed_library(tmp_path / "lib", spec)
    cfg = HostConfig(fleet="f", spec=spec, library_dir=tmp_path / "lib",
                     root_behavior="SquadControl", **kw)  # fmt: skip
    fs = FakeSession()
    host = HostProcess(cfg, fs)  # type: ignore[arg-type]
    for aid, t in ROBOTS.items():
        host.roster.apply(f"swarm/f/alive/{t}/{aid}", True)
        host.roster.heard(aid, t)
    host._rescale(host.roster.settle_now())
    return host, fs


def _draft() -> HFA:
    return approach2()


def _train(host: HostProcess, sid: str, op: str, **args: Any) -> Any:
    return host.training.op(TrainRequest(sid, op, args))


def _feed(host: HostProcess, aid: str, tick: int, **features: float) -> None:
    host.states.put(aid, AgentState(aid, ROBOTS[aid], tick, 0.0, features=features))
    host.poll_once()


def test_a_session_holds_the_controllers_commands_and_stop_hands_the_robot_back(
    tmp_path: Path,
) -> None:
    host, fs = _host(tmp_path)
    host.tick(1)  # SquadControl leaves Start: SquadSearch sends Approach to the infantry
    first = fs.commands("infantry-0")
    assert [c.issued_by for c in first] == ["Squad@0"] and first[0].behavior == "Approach"
    rep = _train(host, "s1", "start", agent="infantry-0", behavior=_draft().to_dict(),
                 bindings={"target": EXC})  # fmt: skip
    assert rep.ok, rep.error
    assert fs.commands("infantry-0")[-1].issued_by == "trainer:s1"
    # the controller speaks to the robot under training: held, not sent
    n = len(fs.commands("infantry-0"))
    again = Command(0, "Wander", {}, "Squad@0")
    host.hs._queue("infantry-0", again)
    host.flush_commands()
    assert len(fs.commands("infantry-0")) == n and host.counters["commands_held"] == 1
    refused = _train(host, "s2", "start", agent="infantry-0", library="Approach",
                     bindings={"target": EXC})  # fmt: skip
    assert not refused.ok and "already being trained by session 's1'" in refused.error
    stop = _train(host, "s1", "stop")
    assert stop.ok and stop.data == {"target": "infantry-0", "handed_to": "Squad@0"}
    back = fs.commands("infantry-0")[-1]
    assert back.behavior == "Wander" and back.issued_by == "Squad@0"
    assert back.seq > fs.commands("infantry-0")[-2].seq  # a fresh seq: the robot applies it


def test_stop_without_a_held_command_resends_the_controllers_last_one(tmp_path: Path) -> None:
    host, fs = _host(tmp_path)
    host.tick(1)
    assert _train(host, "s1", "start", agent="infantry-1", behavior=_draft().to_dict(),
                  bindings={"target": EXC}).ok  # fmt: skip
    assert _train(host, "s1", "stop").data["handed_to"] == "Squad@0"
    assert fs.commands("infantry-1")[-1].behavior == "Approach"


def test_undo_puts_the_robot_back_and_redo_records_the_same_transition(tmp_path: Path) -> None:
    host, fs = _host(tmp_path)
    rep = _train(host, "s1", "start", agent="infantry-0", behavior=_draft().to_dict(),
                 bindings={"target": EXC})  # fmt: skip
    assert rep.ok, rep.error
    s = host.training.sessions["s1"]
    assert isinstance(s, AgentSession)
    key = s.keys[0]
    _feed(host, "infantry-0", 1, **{key: 80.0})
    assert _train(host, "s1", "switch", state="go").data["features"] == {"dist": 80.0}
    assert fs.commands("infantry-0")[-1].behavior == "GoTo"
    pairs = list(s.samples)
    undo = _train(host, "s1", "undo")
    assert undo.data["state"] == "start" and undo.data["samples"] == 0
    assert fs.commands("infantry-0")[-1].behavior == "Stop"  # held at Start again
    _train(host, "s1", "switch", state="go")
    assert s.samples == pairs
    st = _train(host, "s1", "status").data
    assert st["samples"][0] == {"state": "start", "next": "go", "default": False,
                                "x": {"dist": 80.0}}  # fmt: skip
    assert st["values"] == {"dist": 80.0} and st["target_kind"] == "agent"


def test_a_released_robot_draft_steps_its_learned_transitions_on_new_states(
    tmp_path: Path,
) -> None:
    host, fs = _host(tmp_path)
    # the demo's Approach (start, go, hold on a distance), untrained, for infantry
    draft = replace(approach_hfa(), name="Guard", agent_type="infantry", samples=(), models=())
    assert _train(host, "s1", "start", agent="infantry-0", behavior=draft.to_dict(),
                  bindings={"target": EXC}).ok  # fmt: skip
    key = host.training.sessions["s1"].keys[0]  # type: ignore[union-attr]
    for t, (d, press) in enumerate([(90.0, "go"), (70.0, "keep"), (10.0, "hold"),
                                    (12.0, "keep"), (80.0, "go")]):  # fmt: skip
        _feed(host, "infantry-0", t, **{key: d})
        if press == "keep":
            _train(host, "s1", "keep")
        else:
            _train(host, "s1", "switch", state=press)
    rel = _train(host, "s1", "release")
    assert rel.ok and rel.data["released"] is True and rel.data["state"] == "go"
    _feed(host, "infantry-0", 10, **{key: 5.0})  # close by: the learned tree says hold
    assert host.training.sessions["s1"].state_name == "hold"
    assert fs.commands("infantry-0")[-1].behavior == "Stop"
    assert _train(host, "s1", "take_over").data["released"] is False
    _feed(host, "infantry-0", 11, **{key: 95.0})  # under the trainer again: no move
    assert host.training.sessions["s1"].state_name == "hold"


def test_start_checks_everything_first_and_sessions_are_capped(tmp_path: Path) -> None:
    host, _ = _host(tmp_path, max_training_sessions=2)
    bad = [
        ({"agent": "infantry-0", "behavior": _draft().to_dict()}, "not bound"),
        ({"agent": "infantry-0", "controller": "Squad@0"}, "exactly one"),
        ({"agent": "infantry-0", "behavior": _draft().to_dict(), "bindings": {"target": EXC},
          "colour": "red"}, "unknown argument"),
        ({"agent": "infantry-0", "behavior": "GoTo"}, "must be an HFA document"),
        ({"agent": "infantry-0", "behavior": _draft().to_dict(),
          "bindings": {"target": {"kind": "ground", "name": "Moon"}}}, "Moon"),
    ]  # fmt: skip
    for args, why in bad:
        rep = _train(host, "x", "start", **args)
        assert not rep.ok and why in rep.error, rep.error
    assert host.training.sessions == {} and host.rejects.by_kind()["train_op"] == len(bad)
    hold = HFA("Hold", states=(StateSpec("start"), StateSpec("wait", "Stop"))).to_dict()
    assert _train(host, "a", "start", agent="infantry-0", behavior=hold).ok
    assert _train(host, "b", "start", controller="Squad@0", library="SquadControl").ok
    third = _train(host, "c", "start", agent="infantry-1", behavior=hold)
    assert not third.ok and "2 training sessions are open" in third.error


def test_a_controller_session_and_set_behavior_refuse_each_other(tmp_path: Path) -> None:
    host, _ = _host(tmp_path)
    assert _train(host, "c1", "start", controller="Squad@0", library="SquadControl").ok
    rep = host.ops.op(HostRequest("set_behavior", {"controller": "Squad@0",
                                                   "behavior": "SquadSearch"}))  # fmt: skip
    assert not rep.ok and "being trained by session 'c1'" in rep.error
    assert _train(host, "c1", "stop").data["handed_to"] == "SquadControl"
    rep = host.ops.op(HostRequest("set_behavior", {"controller": "Squad@0",
                                                   "behavior": "SquadSearch"}))  # fmt: skip
    assert rep.ok and rep.data["pinned"] and host.hs.root_behavior == "SquadSearch"
    # a rescale keeps what the top controller was told to run
    host._rescale(RosterChange({**ROBOTS, "infantry-2": "infantry"}, ("infantry-2",), ()))
    assert host.hs.runtime is not None
    runner = host.hs.runtime.controller_runners["Squad"]
    assert runner.stack(0)[0] == "SquadSearch"


def test_an_unformable_hierarchy_waits_out_the_grace_period_quietly(
    caplog: pytest.LogCaptureFixture,
) -> None:
    from tests.controller_host.test_host_units import Clock

    spec = squad_spec()
    clk = Clock()
    nh = NetHierarchy(spec, controller_library(), formation_grace=5.0, clock=clk)
    few = RosterChange({"infantry-0": "infantry"}, ("infantry-0",), ())
    with caplog.at_level(logging.INFO, logger="controller_host.net_subordinates"):
        nh.rescale(few, {})
        nh.rescale(few, {})
        nh.check_formation()
        assert [r.levelno for r in caplog.records] == [logging.INFO]  # once, at info
        clk.t += 6.0
        nh.check_formation()
        nh.check_formation()
        assert [r.levelno for r in caplog.records] == [logging.INFO, logging.WARNING]
        assert "no hierarchy" in caplog.records[-1].getMessage()


def test_a_new_joint_version_reaches_the_controller_running_it(tmp_path: Path) -> None:
    host, fs = _host(tmp_path)
    assert host.ops.op(HostRequest("set_behavior", {"controller": "Squad@0",
                                                    "behavior": "SquadSearch"})).ok  # fmt: skip
    host.flush_commands()
    assert fs.commands("spotter-0")[-1].behavior == "Wander"
    doc = host.ops.op(HostRequest("behavior", {"name": "SquadSearch"})).data["doc"]
    doc["groups"][2]["behavior"] = "Stop"  # spotters now stand still
    rep = host.ops.op(HostRequest("put_joint", {"doc": doc}))
    assert rep.ok and rep.data["version"] == 2, rep.error
    host.poll_once()  # the host publishes it and restarts the controller on it
    assert fs.commands("spotter-0")[-1].behavior == "Stop"
    back = host.ops.op(HostRequest("rollback", {"name": "SquadSearch", "version": 1}))
    assert back.ok and back.data["version"] == 3
    host.poll_once()
    assert fs.commands("spotter-0")[-1].behavior == "Wander"


def test_a_draft_named_outside_the_key_rule_is_refused_and_the_host_restarts(
    tmp_path: Path,
) -> None:
    host, _ = _host(tmp_path)
    doc = {**_draft().to_dict(), "name": "Evil:1"}  # ':' cannot be a key chunk
    rep = _train(host, "e", "start", agent="infantry-0", behavior=doc, bindings={"target": EXC})
    assert not rep.ok and "Evil:1" in rep.error and "behavior name" in rep.error, rep.error
    assert host.rejects.by_kind()["train_op"] == 1
    # a library an older version left with such a file still starts (the file is skipped)
    lib = tmp_path / "lib"
    from swarm_agent.library import content_hash

    body = {"kind": "hfa", "version": 1, "sha256": content_hash(doc), "doc": doc}
    (lib / "Evil:1.v1.json").write_text(json.dumps(body))
    again, _ = _host(tmp_path)
    assert "Evil:1" not in again.library.names() and again.stats()["library_problems"] == 1


def test_an_unwritable_journal_or_library_is_a_clear_refusal_and_nothing_is_lost(
    tmp_path: Path,
) -> None:
    # root ignores permissions: folders under a regular file cannot be written by anyone
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file")
    host, fs = _host(tmp_path, journal_dir=blocker / "journal")
    rep = _train(host, "s1", "start", agent="infantry-0", behavior=_draft().to_dict(),
                 bindings={"target": EXC})  # fmt: skip
    assert rep.ok, rep.error
    s = host.training.sessions["s1"]
    _feed(host, "infantry-0", 1, **{s.keys[0]: 80.0})  # type: ignore[union-attr]
    rep = _train(host, "s1", "switch", state="go")
    assert not rep.ok and "journal" in rep.error and str(blocker) in rep.error, rep.error
    assert len(s.samples) == 2 and fs.commands("infantry-0")[-1].behavior == "GoTo"  # kept
    before = host.library.entry("Approach")
    host.library.root = blocker / "lib"  # the library folder fails the same way (a full disk)
    rep = _train(host, "s1", "save")
    assert not rep.ok and "Approach" in rep.error and str(blocker) in rep.error, rep.error
    assert host.library.entry("Approach") == before  # nothing half-saved in memory
    assert host.rejects.counts()[("train_op", "storage")] == 2
    blocker.unlink()  # room again: the same session saves, nothing was lost
    rep = _train(host, "s1", "save")
    assert rep.ok and rep.data["version"] == before.version + 1, rep.error  # type: ignore[union-attr]
    assert len(host.library.entry("Approach").doc["samples"]) == 2  # type: ignore[union-attr]
    assert (blocker / "lib" / f"Approach.v{rep.data['version']}.json").exists()
    assert (blocker / "journal" / "s1.json").exists()


def test_a_host_op_on_an_unwritable_library_is_refused_and_counted(tmp_path: Path) -> None:
    host, _ = _host(tmp_path)
    blocker = tmp_path / "blocker"
    blocker.write_text("a regular file")
    doc = host.ops.op(HostRequest("behavior", {"name": "SquadSearch"})).data["doc"]
    doc["groups"][2]["behavior"] = "Stop"
    host.library.root = blocker / "lib"
    rep = host.ops.op(HostRequest("put_joint", {"doc": doc}))
    assert not rep.ok and "cannot write the library" in rep.error and str(blocker) in rep.error
    assert host.library.entry("SquadSearch").version == 1  # type: ignore[union-attr]
    assert host.rejects.counts()[("host_op", "storage")] == 1
