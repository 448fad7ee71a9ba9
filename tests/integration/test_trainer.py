"""Teaching a real fleet over loopback with :class:`TrainerClient` (no console): the catalogue
queryables, a robot lesson whose hot push reaches every robot running the behavior, session
ownership and hand-back, rollback, controller behaviors and joint behaviors over the network,
and bad input refused with a reason and counted."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh

from controller_host.controllers import JOINT_SCHEMA
from controller_host.trainer_client import TrainerClient, TrainerError
from swarm_agent.hfa import HFA, FeatureSpec, StateSpec
from swarm_agent.targets import ground, param
from swarm_agent.wire import AgentState, TrainEvent
from swarm_agent.wire.session import open_session
from swarm_cli.testing import Fleet, start_fleet
from tests.integration.harness import REPO, SWARM, wait_until

FLEET, WORLD = "small", "trworld"  # deploy/fleets/small.toml's fleet
EXCAVATOR = ground("ClosestAgent", type="excavator")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    """The shipped small fleet in a world of its own, at most 3 training sessions at a time."""
    run_dir = tmp_path_factory.mktemp("trainer")
    with start_fleet(REPO / "deploy/fleets/small.toml", run_dir=run_dir, world=WORLD, cwd=REPO,
                     host_args=("--max-training-sessions", "3")) as f:  # fmt: skip
        f.wait_formed()
        yield f
    assert f.unclean_exits() == {}, f"processes did not exit cleanly: {f.unclean_exits()}"


class States:
    """Newest AgentState per robot, and every training event."""

    def __init__(self, s: zenoh.Session) -> None:
        self.latest: dict[str, AgentState] = {}
        self.events: list[TrainEvent] = []
        self.subs = [
            s.declare_subscriber(f"swarm/{FLEET}/agent/*/state", self._state),
            s.declare_subscriber(f"swarm/{FLEET}/train/*/event", self._event),
        ]

    def _state(self, sample: zenoh.Sample) -> None:
        st = AgentState.from_wire(sample.payload.to_bytes())
        self.latest[st.id] = st

    def _event(self, sample: zenoh.Sample) -> None:
        self.events.append(TrainEvent.from_wire(sample.payload.to_bytes()))

    def get(self, aid: str) -> AgentState | None:
        return self.latest.get(aid)


def _stats(s: zenoh.Session) -> dict[str, Any]:
    for r in s.get(f"swarm/{FLEET}/host/stats", timeout=3.0):
        if r.ok is not None:
            return msgpack.unpackb(r.ok.payload.to_bytes())  # type: ignore[no-any-return]
    raise AssertionError("no host stats")


def approach2() -> HFA:
    """A two-state Approach (start, go): saved over the demo's running three-state one."""
    return HFA(
        name="Approach",
        agent_type="infantry",
        params=("target",),
        states=(StateSpec("start"), StateSpec("go", "GoTo", bind=(("target", param("target")),))),
        features=(FeatureSpec("dist", "DistanceTo", bind=(("target", param("target")),)),),
    )


def _switch(lesson: Any, state: str) -> dict[str, Any]:
    """Switch once the robot publishes the draft's features (a state or two after start)."""
    out: dict[str, Any] = {}

    def ok() -> bool:
        try:
            out.update(lesson.switch(state))
            return True
        except TrainerError as exc:
            assert "does not publish" in str(exc) or "no state" in str(exc), exc
            return False

    assert wait_until(ok, 15)
    return out


def test_the_catalogue_comes_from_the_host(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        tc = TrainerClient(s, FLEET)
        v = tc.vocabulary()
        names = {b["name"]: b for b in v["behaviors"]}
        assert names["GoTo"]["params"] == ["target"]
        feats = {f["name"]: f for f in v["features"]}
        assert {"DistanceTo", "Group", "@done"} <= set(feats)
        assert (feats["DistanceTo"]["kind"], feats["DistanceTo"]["kind_code"]) == ("continuous", 1)
        assert "ClosestAgent" in {t["name"] for t in v["targets"]}
        assert {h["name"] for h in v["hfas"]} >= {"Approach", "SquadControl"}
        assert {j["name"] for j in v["joint"]} >= {"SquadSearch", "SquadRegroup"}
        assert [g["of"] for g in v["controllers"]["Squad"]["groups"]] == [
            "excavator", "infantry", "spotter"]  # fmt: skip
        assert "mean" in v["aggregators"] and "infantry" in v["agent_types"]
        idx = {b["name"]: b for b in tc.library()}
        assert idx["Approach"]["kind"] == "hfa" and idx["Approach"]["latest"] >= 1
        assert idx["Approach"]["versions"][0]["states"] == ["start", "go", "hold"]
        assert idx["SquadSearch"]["kind"] == "joint"
        doc = tc.behavior("Approach", 1)
        assert doc["version"] == 1 and doc["doc"]["name"] == "Approach"
        with pytest.raises(TrainerError, match="no version 99"):
            tc.behavior("Approach", 99)


def test_bad_starts_are_refused_with_a_reason_and_change_nothing(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        tc = TrainerClient(s, FLEET)
        before = _stats(s)["rejects"].get("train_op", 0)
        cases = [
            (dict(agent="nobody-7", behavior=approach2(), bindings={"target": EXCAVATOR}),
             "not in the roster"),
            (dict(agent="infantry-0", behavior=approach2()), "not bound"),
            (dict(agent="infantry-0", behavior=approach2(),
                  bindings={"target": EXCAVATOR, "extra": EXCAVATOR}), "not parameters"),
            (dict(agent="infantry-0", behavior=approach2(),
                  bindings={"target": ground("Nowhere")}), "Nowhere"),
            (dict(agent="infantry-0", behavior=HFA("Bad", states=(
                StateSpec("start"), StateSpec("x", "Fly")))), "Fly"),
            (dict(agent="excavator-0", behavior=approach2(), bindings={"target": EXCAVATOR}),
             "is for infantry"),
            (dict(controller="Nope@0", library="SquadControl"), "not in the current hierarchy"),
            (dict(agent="infantry-0", library="NoSuchThing"), "no HFA"),
        ]  # fmt: skip
        for kw, why in cases:
            with pytest.raises(TrainerError, match=why):
                tc.start(**kw)
        assert tc.sessions() == []
        assert _stats(s)["rejects"]["train_op"] == before + len(cases)


def test_a_lesson_saves_a_two_state_approach_that_reaches_every_robot_running_it(
    fleet: Fleet,
) -> None:
    with open_session(fleet.options()) as s:
        watch = States(s)
        tc = TrainerClient(s, FLEET)
        # the demo's Squad runs the three-state Approach on both infantry robots
        assert wait_until(lambda: all((st := watch.get(a)) is not None and st.stack[:1] == (
            "Approach",) for a in ("infantry-0", "infantry-1")), 20)  # fmt: skip
        v_before = watch.get("infantry-1").version  # type: ignore[union-attr]
        assert v_before >= 1
        lesson = tc.start(agent="infantry-0", behavior=approach2(),
                          bindings={"target": EXCAVATOR}, sid="les1")  # fmt: skip
        assert lesson.states == ["start", "go"] and lesson.features == ["dist"]
        with pytest.raises(TrainerError, match="already being trained by session 'les1'"):
            tc.start(agent="infantry-0", library="Approach", bindings={"target": EXCAVATOR})
        assert wait_until(lambda: watch.get("infantry-0").status == "training:les1", 10)  # type: ignore[union-attr]
        assert watch.get("infantry-0").commander == "trainer:les1"  # type: ignore[union-attr]
        rep = _switch(lesson, "go")
        assert rep["state"] == "go" and rep["samples"] == 2 and set(rep["features"]) == {"dist"}
        assert lesson.undo()["state"] == "start"  # the state comes back with the samples
        assert _switch(lesson, "go")["samples"] == 2  # redo: the same Start -> go pair
        st = lesson.status()
        assert [(x["state"], x["next"], x["default"]) for x in st["samples"]] == [
            ("start", "go", False), ("go", "go", True)]  # fmt: skip
        assert set(st["samples"][0]["x"]) == {"dist"} and st["state"] == "go"
        assert lesson.keep()["samples"] == 3
        saved = lesson.save()
        assert saved["name"] == "Approach" and saved["version"] == v_before + 1
        # the robot running the old three-state version moves to the new one and lives on
        assert wait_until(lambda: watch.get("infantry-1").version == saved["version"], 15)  # type: ignore[union-attr]
        tick = watch.get("infantry-1").tick  # type: ignore[union-attr]
        assert wait_until(lambda: watch.get("infantry-1").tick > tick + 5, 10)  # type: ignore[union-attr]
        assert watch.get("infantry-1").stack[:1] == ("Approach",)  # type: ignore[union-attr]
        assert watch.get("infantry-1").stack[1] in ("start", "go")  # type: ignore[union-attr,index]
        assert {"started", "sample", "undo", "saved"} <= {e.kind for e in watch.events}
        # release: the draft runs on its own; take over; stop hands the robot back
        assert lesson.release()["released"] is True
        assert tc.sessions()[0]["released"] is True
        assert lesson.take_over()["released"] is False
        done = lesson.stop()
        assert done["target"] == "infantry-0" and done["handed_to"] == "Squad@0"
        assert wait_until(lambda: watch.get("infantry-0").commander == "Squad@0", 10)  # type: ignore[union-attr]
        assert watch.get("infantry-0").status == "ok"  # type: ignore[union-attr]
        assert tc.sessions() == []
        # roll back: the three-state version becomes the newest and reaches the robots
        back = tc.rollback("Approach", v_before)
        assert back == {"name": "Approach", "version": saved["version"] + 1, "from": v_before}
        assert wait_until(lambda: all(watch.get(a).version == back["version"]  # type: ignore[union-attr]
                                      for a in ("infantry-0", "infantry-1")), 15)  # fmt: skip
        idx = {b["name"]: b for b in tc.library()}["Approach"]
        assert idx["latest"] == back["version"]
        assert idx["versions"][-1]["states"] == ["start", "go", "hold"]
        assert idx["versions"][-1]["note"] == f"rollback to v{v_before}"
        with pytest.raises(TrainerError, match="nothing to roll back"):
            tc.rollback("Approach", v_before)


def test_sessions_are_capped(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        tc = TrainerClient(s, FLEET)
        lessons = [tc.start(agent=a, behavior=HFA("Hold", states=(
            StateSpec("start"), StateSpec("wait", "Stop")))) for a in (
            "infantry-0", "infantry-1", "spotter-0")]  # fmt: skip
        with pytest.raises(TrainerError, match="3 training sessions are open"):
            tc.start(agent="excavator-0", behavior=HFA("Hold", states=(StateSpec("start"),)))
        assert sorted(x["sid"] for x in tc.sessions()) == sorted(x.sid for x in lessons)
        for x in lessons:
            x.stop()
        assert tc.sessions() == []


def test_controller_lessons_joint_behaviors_and_what_a_controller_runs(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        watch = States(s)
        tc = TrainerClient(s, FLEET)
        joint = {"schema": JOINT_SCHEMA, "v": 1, "name": "SquadHold", "controller_type": "Squad",
                 "groups": [{"group": g, "behavior": "Stop", "bind": {}} for g in range(3)],
                 "doc": "everyone stands still"}  # fmt: skip
        made = tc.put_joint(joint)
        assert made["name"] == "SquadHold" and made["version"] == 1
        with pytest.raises(TrainerError, match="no group 3"):
            tc.put_joint({**joint, "groups": [{"group": 3, "behavior": "Stop", "bind": {}}]})
        with pytest.raises(TrainerError, match="unknown behavior 'Fly'"):
            tc.put_joint({**joint, "groups": [{"group": 0, "behavior": "Fly", "bind": {}}]})
        with pytest.raises(TrainerError, match="not in the hierarchy"):
            tc.put_joint({**joint, "controller_type": "Platoon"})
        assert "SquadHold" in {j["name"] for j in tc.vocabulary()["joint"]}
        run = tc.set_behavior("Squad@0", "SquadHold")
        assert run == {"controller": "Squad@0", "behavior": "SquadHold", "pinned": True}
        assert wait_until(lambda: all((st := watch.get(a)) is not None and st.stack[:1] == (
            "Stop",) for a in ("infantry-0", "infantry-1")), 15)  # fmt: skip
        with pytest.raises(TrainerError, match="unknown"):
            tc.set_behavior("Squad@0", "NoSuchBehavior")
        with pytest.raises(TrainerError, match="not in the hierarchy"):
            tc.set_behavior("Squad@9", "SquadHold")
        # a controller lesson: the controller runs the draft; nobody else may take it
        lesson = tc.start(controller="Squad@0", library="SquadControl", sid="ctl1")
        assert lesson.target_kind == "controller" and "search" in lesson.states
        with pytest.raises(TrainerError, match="being trained by session 'ctl1'"):
            tc.set_behavior("Squad@0", "SquadSearch")
        with pytest.raises(TrainerError, match="already being trained"):
            tc.start(controller="Squad@0", library="SquadControl")
        rep = lesson.switch("search")
        assert rep["state"] == "search" and set(rep["features"]) == {"spot_far"}
        assert wait_until(lambda: watch.get("spotter-0").stack[:1] == ("Wander",), 15)  # type: ignore[union-attr]
        assert lesson.undo()["state"] == "start"
        stop = lesson.stop()
        assert stop["handed_to"] == "SquadHold"  # what it ran before the lesson
        assert wait_until(lambda: watch.get("spotter-0").stack[:1] == ("Stop",), 15)  # type: ignore[union-attr]
        tc.set_behavior("Squad@0", "SquadControl")


def test_malformed_host_ops_are_refused_and_counted(fleet: Fleet) -> None:
    with open_session(fleet.options()) as s:
        tc = TrainerClient(s, FLEET)
        before = _stats(s)["rejects"].get("host_op", 0)
        replies = list(s.get(f"swarm/{FLEET}/host/op", payload=b"\x93not-msgpack", timeout=3))
        assert replies and replies[0].ok is not None
        with pytest.raises(TrainerError, match="missing argument"):
            tc.host_op("rollback", name="Approach")
        with pytest.raises(TrainerError, match="unknown argument"):
            tc.host_op("sessions", everything=True)
        with pytest.raises(TrainerError, match="not a version number"):
            tc.rollback("Approach", -1)
        with pytest.raises(TrainerError, match="no behavior"):
            tc.rollback("Nothing", 1)
        st = _stats(s)
        assert st["rejects"]["host_op"] == before + 5
        assert st["rejects_by_reason"]["host_op/not_msgpack"] == 1


def _cli(fleet: Fleet, *args: str) -> subprocess.CompletedProcess[str]:
    z = ["--mode", "client", "--connect", fleet.endpoint]
    cmd = [*SWARM, "trainer", args[0], "--fleet", FLEET, *z, *args[1:]]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)


def test_swarm_trainer_subcommands_drive_a_session_from_the_shell(
    fleet: Fleet, tmp_path: Path
) -> None:
    v = _cli(fleet, "vocab", "--json")
    assert v.returncode == 0, v.stderr
    assert "GoTo" in {b["name"] for b in json.loads(v.stdout)["behaviors"]}
    lib = _cli(fleet, "library")
    assert lib.returncode == 0 and "Approach" in lib.stdout and "SquadSearch" in lib.stdout
    draft = tmp_path / "draft.json"
    draft.write_text(approach2().to_json(), encoding="utf-8")
    bind = "target=ClosestAgent(type=excavator)"
    st = _cli(fleet, "start", "--agent", "infantry-1", "--behavior", str(draft),
              "--bind", bind, "--sid", "cli1", "--json")  # fmt: skip
    assert st.returncode == 0, st.stderr
    assert json.loads(st.stdout)["states"] == ["start", "go"]
    assert "cli1" in _cli(fleet, "sessions").stdout
    assert wait_until(lambda: _cli(fleet, "switch", "--sid", "cli1", "go").returncode == 0, 20)
    status = _cli(fleet, "status", "--sid", "cli1", "--json")
    assert json.loads(status.stdout)["samples"][0]["next"] == "go"
    assert _cli(fleet, "undo", "--sid", "cli1").returncode == 0
    stop = _cli(fleet, "stop", "--sid", "cli1", "--json")
    assert json.loads(stop.stdout)["target"] == "infantry-1"
    bad = _cli(fleet, "switch", "--sid", "cli1", "go")
    assert bad.returncode == 1 and "no training session 'cli1'" in bad.stderr
    worse = _cli(fleet, "start", "--agent", "infantry-1", "--library", "Approach",
                 "--bind", "target=((")  # fmt: skip
    assert worse.returncode == 2 and "--bind target" in worse.stderr
    for name in ("vocab", "start", "switch", "rollback", "put-joint", "take-over"):
        h = subprocess.run([*SWARM, "trainer", name, "--help"], capture_output=True, text=True,
                           timeout=60, check=False)  # fmt: skip
        assert h.returncode == 0 and f"example:\n  swarm trainer {name} --fleet" in h.stdout


def test_the_example_lesson_teaches_guard_and_the_infantry_run_it(fleet: Fleet) -> None:
    script = Path(__file__).resolve().parents[2] / "examples" / "lessons" / "approach.py"
    with open_session(fleet.options()) as s:
        watch = States(s)
        r = subprocess.run([sys.executable, str(script), "--fleet", FLEET, "--connect",
                            fleet.endpoint, "--seconds", "6", "--deploy"],
                           capture_output=True, text=True, timeout=120, check=False)  # fmt: skip
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout)
        assert out["name"] == "Guard" and out["version"] == 1 and out["samples"] >= 4
        assert out["running"]["behavior"] == "SquadGuard"
        assert wait_until(lambda: all((st := watch.get(a)) is not None and st.stack[:1] == (
            "Guard",) and st.version == 1 for a in ("infantry-0", "infantry-1")), 15)  # fmt: skip
        idx = {b["name"]: b for b in TrainerClient(s, FLEET).library()}
        assert idx["Guard"]["versions"][0]["states"] == ["start", "go", "hold"]
        TrainerClient(s, FLEET).set_behavior("Squad@0", "SquadControl")
